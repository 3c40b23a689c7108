#include "serve/remote_policy.h"

#include <cstring>

#include "eval/model_policy.h"
#include "serve/policy_service.h"

namespace fibertune::serve {

RemotePolicy::RemotePolicy(RemotePolicyOptions options)
    : options_(std::move(options)), client_(std::make_unique<WebsocketClient>(options_.url)) {
  metadata_ = decode_message(client_->metadata());
}

void RemotePolicy::reset(uint64_t episode_seed) {
  episode_seed_ = episode_seed;
  calls_ = 0;
}

torch::Tensor RemotePolicy::sample_actions(const eval::Observation& obs) {
  std::optional<uint64_t> seed;
  if (options_.send_seed) seed = eval::sample_seed(episode_seed_, calls_);
  ++calls_;
  const auto frame = encode_message(observation_message(obs, options_.map, options_.cameras, seed));
  const NdArray actions = reply_actions(decode_message(client_->request(frame)));
  auto out = torch::empty({actions.shape[0], actions.shape[1]}, torch::kFloat);
  std::memcpy(out.data_ptr<float>(), actions.data.data(), actions.data.size());
  return out;
}

}  // namespace fibertune::serve
