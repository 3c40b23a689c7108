// A policy served over openpi's protocol behind the evaluation Policy seam: `fibertune eval
// --server ws://HOST:PORT` runs the same paired trials against any such server (ours, or
// openpi's own scripts/serve_policy.py) as `eval --checkpoint` runs in process.
//
// Each query sends the observation under an observation map (serve/obs_map.h; the cameras in
// the environment's order) and, unless disabled, the sampling seed eval's ModelPolicy would use
// (kSampleSeedKey), so our server reproduces the in-process trials exactly; other servers
// ignore the key.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "eval/policy.h"
#include "serve/obs_map.h"
#include "serve/websocket_client.h"

namespace fibertune::serve {

struct RemotePolicyOptions {
  std::string url;                   // ws://HOST:PORT
  ObsMap map;                        // how the observation is keyed
  std::vector<std::string> cameras;  // environment camera names, in the map's slot order
  bool send_seed = true;
};

class RemotePolicy : public eval::Policy {
 public:
  // Connects (throws fibertune::Error when the server cannot be reached).
  explicit RemotePolicy(RemotePolicyOptions options);
  std::string name() const override { return options_.url; }
  void reset(uint64_t episode_seed) override;
  // [horizon, action_dim] float32 as the server sent them. Throws fibertune::Error on the
  // server's error text or a reply without actions.
  torch::Tensor sample_actions(const eval::Observation& obs) override;
  // The server's metadata frame, decoded.
  const Message& metadata() const { return metadata_; }

 private:
  RemotePolicyOptions options_;
  std::unique_ptr<WebsocketClient> client_;
  Message metadata_;
  uint64_t episode_seed_ = 0;
  int64_t calls_ = 0;
};

}  // namespace fibertune::serve
