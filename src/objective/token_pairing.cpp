#include "objective/token_pairing.h"

#include <cmath>

#include "core/error.h"

namespace fibertune {
namespace {

int64_t square_side(int64_t count, const char* who, int64_t student, int64_t teacher) {
  const auto side = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(count))));
  check(side * side == count, "token pairing: ", who, " token count ", count, " is not a square grid (student ",
        student, ", teacher ", teacher, "); pair them with an explicit adapter");
  return side;
}

}  // namespace

torch::Tensor pair_teacher_tokens(const torch::Tensor& teacher, int64_t student_tokens) {
  check(teacher.dim() == 3, "teacher tokens: expected [B, T, d_t], got ", teacher.sizes());
  const int64_t teacher_tokens = teacher.size(1);
  if (teacher_tokens == student_tokens) return teacher;
  const int64_t ts = square_side(teacher_tokens, "teacher", student_tokens, teacher_tokens);
  const int64_t ss = square_side(student_tokens, "student", student_tokens, teacher_tokens);
  // [B, T_t, d_t] -> [B, d_t, h, w] -> resample -> [B, T, d_t]
  const auto grid = teacher.transpose(1, 2).reshape({teacher.size(0), teacher.size(2), ts, ts});
  const auto resampled = torch::nn::functional::interpolate(grid, torch::nn::functional::InterpolateFuncOptions()
                                                                      .size(std::vector<int64_t>{ss, ss})
                                                                      .mode(torch::kBilinear)
                                                                      .align_corners(false));
  return resampled.reshape({teacher.size(0), teacher.size(2), student_tokens}).transpose(1, 2).contiguous();
}

}  // namespace fibertune
