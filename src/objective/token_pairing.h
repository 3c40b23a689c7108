// Token pairing between student and teacher (Appendix B.4): the alignment compares token t of
// the student's image-token span with token t of the teacher's patch grid. Identity when the
// counts match; otherwise the teacher's square patch grid is resampled bilinearly
// (align_corners = false) to the student's square grid.
#pragma once

#include <torch/torch.h>

namespace fibertune {

// teacher [B, T_t, d_t] -> [B, T, d_t]. Errors, naming both counts, when a count that needs
// resampling is not a perfect square.
torch::Tensor pair_teacher_tokens(const torch::Tensor& teacher, int64_t student_tokens);

}  // namespace fibertune
