// Temporal ensembling of action chunks (ACT: Zhao et al. 2023, "Learning Fine-Grained Bimanual
// Manipulation with Low-Cost Hardware", Sec. 3.3; ref: lerobot
// src/lerobot/policies/act/modeling_act.py ACTTemporalEnsembler). A policy queried at every
// control step predicts each future step several times, once per chunk still covering it; the
// action executed is their weighted mean, w_i = exp(-coeff * i) with i = 0 the oldest
// prediction. Consecutive flow-matching samples disagree about the approach (each query draws
// fresh noise), so executing the newest chunk alone dithers when replanning often; the mean
// keeps the reactivity of frequent queries without the jumps.
//
// coeff > 0 favours older predictions (ACT's 0.01 is nearly uniform), coeff < 0 newer ones.
#pragma once

#include <cstdint>
#include <deque>
#include <span>
#include <vector>

namespace fibertune::eval {

class TemporalEnsemble {
 public:
  TemporalEnsemble(int64_t action_dim, double coeff);

  // Forgets every stored chunk (a new episode).
  void reset();
  // Stores the chunk predicted at control step `step`: `horizon` rows of action_dim values,
  // row-major, row k the action for step + k. Steps must not decrease between calls.
  void add(int64_t step, std::span<const float> chunk, int64_t horizon);
  // The ensembled action for `step` (action_dim values), from every stored chunk that covers
  // it; chunks that end before `step` are dropped. Throws fibertune::Error when none covers it.
  std::vector<float> action(int64_t step);

 private:
  struct Chunk {
    int64_t start;
    int64_t horizon;
    std::vector<float> values;  // [horizon, action_dim]
  };
  int64_t action_dim_;
  double coeff_;
  std::deque<Chunk> chunks_;  // oldest first
};

}  // namespace fibertune::eval
