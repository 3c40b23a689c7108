#include "serve/model_service.h"

#include <chrono>

#include "core/error.h"
#include "serve/msgpack_numpy.h"

namespace fibertune::serve {

ModelBatchPolicy::ModelBatchPolicy(const std::filesystem::path& checkpoint, const eval::ModelPolicyOptions& options,
                                   uint64_t replica)
    : model_(checkpoint, options), replica_(replica) {}

std::vector<PolicyReply> ModelBatchPolicy::infer(const std::vector<const PolicyQuery*>& queries) {
  const auto start = std::chrono::steady_clock::now();
  std::vector<const eval::Observation*> observations;
  for (const auto* q : queries) observations.push_back(&q->obs);
  const uint64_t seed = queries.front()->sample_seed ? *queries.front()->sample_seed
                                                     : eval::sample_seed(~replica_, static_cast<int64_t>(calls_++));
  const torch::Tensor chunks = model_.sample_batch(observations, seed);  // [B, H, A]
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  std::vector<PolicyReply> replies;
  for (int64_t i = 0; i < chunks.size(0); ++i) {
    const auto chunk = chunks[i].contiguous();
    PolicyReply r;
    r.horizon = chunk.size(0);
    r.action_dim = chunk.size(1);
    r.actions.assign(chunk.data_ptr<float>(), chunk.data_ptr<float>() + chunk.numel());
    r.infer_ms = ms;
    replies.push_back(std::move(r));
  }
  return replies;
}

PolicyInputs ModelBatchPolicy::inputs() const {
  PolicyInputs in;
  for (const auto& slot : model_.processor().cameras)
    in.camera_names.push_back(eval::observation_camera_name(slot.key));
  in.state_dim = model_.processor().state_dim;
  return in;
}

std::vector<std::string> ModelBatchPolicy::camera_keys() const {
  std::vector<std::string> keys;
  for (const auto& slot : model_.processor().cameras) keys.push_back(slot.key);
  return keys;
}

std::string ModelBatchPolicy::metadata(const std::string& obs_map, int64_t max_batch) const {
  const auto& p = model_.processor();
  Packer m;
  m.map(7);
  m.key("policy").text(p.policy.name);
  m.key("action_horizon").integer(model_.horizon());
  m.key("action_dim").integer(p.action_dim);
  m.key("state_dim").integer(p.state_dim);
  m.key("image_size").integer(p.image_size);
  m.key("observation_map").text(obs_map);
  m.key("max_batch").integer(max_batch);
  return m.take();
}

PolicyQuery ModelBatchPolicy::warm_up_query() const {
  const auto& p = model_.processor();
  PolicyQuery q;
  q.obs.task = "warm up";
  q.obs.state.assign(static_cast<size_t>(p.state_dim), 0.0f);
  for (const auto& name : inputs().camera_names)
    if (!name.empty())
      q.obs.images[name] = {static_cast<int>(p.image_size), static_cast<int>(p.image_size),
                            std::vector<uint8_t>(static_cast<size_t>(p.image_size * p.image_size * 3), 0)};
  q.sample_seed = 0;
  return q;
}

}  // namespace fibertune::serve
