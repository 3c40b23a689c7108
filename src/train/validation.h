// The validation task loss: the policy's flow-matching loss on a fixed set of held-out batches
// (data.val_fraction's episodes), logged as metrics.jsonl's val_task_loss every
// train.val_every steps. The batches are drawn once, in the loader's order for the run's data
// seed, and each batch's flow noise and time come from a generator keyed by its position alone,
// so the value moves only with the weights: two arms of a comparison and a resumed run see the
// same set and the same noise. train.diagnose_every computes the paper's diagnostics on the
// same frames.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <memory>
#include <vector>

#include "data/loader.h"
#include "diagnostics/cross_fit.h"
#include "models/policy.h"
#include "nn/batch.h"

namespace fibertune {

class FrameSource;
class Teacher;

class ValidationSet {
 public:
  // Reads `batches` batches of `options` (its episodes the validation split) onto `device`.
  // Throws fibertune::Error when the episodes hold fewer frames than one batch.
  ValidationSet(std::shared_ptr<const FrameSource> source, LoaderOptions options, int64_t batches,
                const torch::Device& device);

  // The mean task loss over the set, without gradients; `seed` keys the noise (the run seed).
  double task_loss(PolicyModel& policy, uint64_t seed) const;

  // The paper's diagnostics (Section 4.4) on the set, without gradients: `hook`'s tokens of
  // every frame, the teacher's tokens of the same camera image (paired), and each frame's first
  // action, with the frames in dataset order so that the cross-fit folds keep an episode's
  // frames together. `seed` keys the flow noise of the forward pass, as for task_loss.
  Diagnostics diagnostics(PolicyModel& policy, Teacher& teacher, PolicyHook hook, uint64_t seed) const;

 private:
  std::vector<Batch> batches_;
};

}  // namespace fibertune
