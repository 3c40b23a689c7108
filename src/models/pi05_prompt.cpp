#include "models/pi05_prompt.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>

#include "core/error.h"
#include "core/log.h"

namespace fibertune {
namespace {

constexpr int kBins = 256;

// Python's str.strip() without arguments strips Unicode whitespace; task strings are ASCII in
// practice, and these are the ASCII whitespace characters str.isspace() accepts.
bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\v' || c == '\f' || (c >= '\x1c' && c <= '\x1f');
}

// The left edges of the 256 bins, -1 + k / 128 (exact in float64).
const std::array<double, kBins>& edges() {
  static const auto table = [] {
    std::array<double, kBins> e{};
    for (int k = 0; k < kBins; ++k) e[k] = -1.0 + k * (2.0 / kBins);
    return e;
  }();
  return table;
}

// Truncation is what LeRobot and openpi do, but a prompt cut before its state is a policy that
// cannot see its own arm: say so, once a process.
void warn_truncated(int64_t tokens, int64_t length) {
  static std::atomic<bool> warned{false};
  if (warned.exchange(true)) return;
  log_warn("pi0.5 prompt: ", tokens, " tokens cut to the config's tokenizer_max_length ", length,
           "; the text past it (the state, for a long task) is not seen by the policy");
}

}  // namespace

std::string clean_task(std::string_view task) {
  size_t begin = 0, end = task.size();
  while (begin < end && is_space(task[begin])) ++begin;
  while (end > begin && is_space(task[end - 1])) --end;
  std::string out(task.substr(begin, end - begin));
  std::replace(out.begin(), out.end(), '_', ' ');
  std::replace(out.begin(), out.end(), '\n', ' ');
  return out;
}

int state_bin(double value) {
  // ref: numpy digitize(x, bins) with increasing bins = the i with bins[i-1] <= x < bins[i];
  // NaN sorts after every edge.
  if (std::isnan(value)) return kBins - 1;
  const auto& e = edges();
  return static_cast<int>(std::upper_bound(e.begin(), e.end(), value) - e.begin()) - 1;
}

std::vector<int> discretize_state(const torch::Tensor& state) {
  check(state.defined() && state.dim() == 1 && state.is_floating_point(),
        "pi0.5 prompt: state must be a float [D] tensor, got ", state.defined() ? state.sizes() : torch::IntArrayRef{});
  const auto values = state.to(torch::kCPU, torch::kDouble).contiguous();
  const double* p = values.data_ptr<double>();
  std::vector<int> bins(values.numel());
  for (size_t i = 0; i < bins.size(); ++i) bins[i] = state_bin(p[i]);
  return bins;
}

std::string pi05_prompt(std::string_view task, const std::vector<int>& bins) {
  std::string state;
  for (size_t i = 0; i < bins.size(); ++i) {
    if (i) state += ' ';
    state += std::to_string(bins[i]);
  }
  return "Task: " + clean_task(task) + ", State: " + state + ";\nAction: ";
}

PromptTokens tokenize_pi05_prompts(const Tokenizer& tokenizer, const std::vector<std::string>& tasks,
                                   const torch::Tensor& state, const Pi05PromptOptions& options) {
  const auto batch = static_cast<int64_t>(tasks.size());
  const int64_t length = options.max_length;
  check(length >= 1, "pi0.5 prompt: max_length must be at least 1, got ", length);
  if (options.discrete_state) {
    check(state.defined() && state.dim() == 2 && state.size(0) == batch,
          "pi0.5 prompt: state must be [B, D] with B = ", batch, " tasks, got ",
          state.defined() ? state.sizes() : torch::IntArrayRef{});
  }
  // ref: openpi tokenizer.py pads with a literal 0 (PaliGemma's pad id), whatever the model says.
  PromptTokens out{torch::zeros({batch, length}, torch::kLong), torch::zeros({batch, length}, torch::kBool)};
  auto tokens = out.tokens.accessor<int64_t, 2>();
  auto mask = out.mask.accessor<bool, 2>();
  for (int64_t b = 0; b < batch; ++b) {
    std::vector<int> ids;
    if (options.discrete_state) {
      ids = tokenizer.encode(pi05_prompt(tasks[b], discretize_state(state[b])), /*add_bos=*/true);
    } else {
      // ref: openpi tokenizer.py, pi0 format: "\n" tokenised separately as the start of answer.
      ids = tokenizer.encode(clean_task(tasks[b]), /*add_bos=*/true);
      const auto newline = tokenizer.encode("\n", /*add_bos=*/false);
      ids.insert(ids.end(), newline.begin(), newline.end());
    }
    const auto count = static_cast<int64_t>(ids.size());
    if (count > length) warn_truncated(count, length);
    const int64_t n = std::min<int64_t>(count, length);
    for (int64_t i = 0; i < n; ++i) {
      tokens[b][i] = ids[i];
      mask[b][i] = true;
    }
  }
  return out;
}

}  // namespace fibertune
