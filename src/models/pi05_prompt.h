// The pi0.5 language prompt: task text and discretised state, tokenised to a fixed length.
//
// ref: openpi src/openpi/models/tokenizer.py PaligemmaTokenizer.tokenize and LeRobot
// processor_pi05.py Pi05PrepareStateTokenizerProcessorStep (pi05_lerobot.md section 3.4):
//   text   = task.strip().replace("_", " ").replace("\n", " ")      (no lowercasing)
//   bins   = digitize(state, linspace(-1, 1, 257)[:-1]) - 1         (state already normalised)
//   prompt = "Task: {text}, State: {b0 b1 ... bn};\nAction: "         (trailing space)
//   tokens = encode(prompt, add_bos=True), right-padded with pad id 0 (mask false) or cut to
//            max_length (mask all true); no EOS.
// The state is discretised at its native dimension (not padded to 32). With
// discrete_state = false (openpi's pi0 format) the prompt is encode(text, add_bos=True)
// followed by encode("\n") tokenised on its own.
#pragma once

#include <torch/torch.h>

#include <string>
#include <string_view>
#include <vector>

#include "models/tokenizer.h"

namespace fibertune {

struct Pi05PromptOptions {
  int64_t max_length = 200;    // tokens per prompt, BOS included (LeRobot/openpi: 200)
  bool discrete_state = true;  // put the discretised state in the prompt (pi0.5)
};

// task.strip() (Python whitespace) with '_' and '\n' replaced by spaces.
std::string clean_task(std::string_view task);

// The bin of each value: -1 below -1, 0..255 for [-1, 1) in steps of 1/128, 255 from 0.9921875
// up, +inf and NaN 255, -inf -1 (numpy digitize, compared exactly in float64).
int state_bin(double value);
// state [D] (any float dtype) -> its bins.
std::vector<int> discretize_state(const torch::Tensor& state);

// "Task: {clean_task(task)}, State: {bins joined by ' '};\nAction: ".
std::string pi05_prompt(std::string_view task, const std::vector<int>& bins);

struct PromptTokens {
  torch::Tensor tokens;  // [B, L] int64, id 0 (PaliGemma's pad) after the prompt
  torch::Tensor mask;    // [B, L] bool, true on prompt tokens
};

// One prompt per row: tasks.size() == B, state [B, D] normalised (ignored, and may be
// undefined, without discrete_state). Throws naming the mismatch when B differs or the state
// is not [B, D] float, or when max_length < 1.
PromptTokens tokenize_pi05_prompts(const Tokenizer& tokenizer, const std::vector<std::string>& tasks,
                                   const torch::Tensor& state, const Pi05PromptOptions& options = {});

}  // namespace fibertune
