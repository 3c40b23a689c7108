// A trained checkpoint behind the Batcher: eval::ModelPolicy's preprocessing, normalisation and
// sampling (one code path with `eval --checkpoint`), for a batch of queries at once.
//
// Sampling seeds: a query carrying kSampleSeedKey is sampled with that seed, as eval's
// ModelPolicy would be (so `eval --server` reproduces `eval --checkpoint`); others take the
// next of the server's own seeds. A batch of several queries is sampled together under its
// first query's seed.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "eval/model_policy.h"
#include "serve/batcher.h"

namespace fibertune::serve {

class ModelBatchPolicy : public BatchPolicy {
 public:
  // `replica` distinguishes the server's own seed streams of several workers.
  ModelBatchPolicy(const std::filesystem::path& checkpoint, const eval::ModelPolicyOptions& options, uint64_t replica);
  std::vector<PolicyReply> infer(const std::vector<const PolicyQuery*>& queries) override;

  eval::ModelPolicy& model() { return model_; }
  // What the checkpoint takes: its camera slots' observation names and state width.
  PolicyInputs inputs() const;
  // The checkpoint's camera dataset keys (for the lerobot observation map).
  std::vector<std::string> camera_keys() const;
  // The metadata frame the server sends first (msgpack map).
  std::string metadata(const std::string& obs_map, int64_t max_batch) const;
  // A query of zeros the policy accepts (the warm-up before the port opens).
  PolicyQuery warm_up_query() const;

 private:
  eval::ModelPolicy model_;
  uint64_t replica_;
  uint64_t calls_ = 0;
};

}  // namespace fibertune::serve
