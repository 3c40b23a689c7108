// The openpi protocol over a Batcher: each frame is decoded (msgpack-numpy) and mapped to a
// policy query on the network thread, queued for inference, and its actions packed as openpi's
// server packs them:
//
//   {"actions": [horizon, action_dim] <f4,
//    "policy_timing": {"infer_ms": ...},                     (the policy's batch)
//    "server_timing": {"infer_ms": ..., "prev_total_ms": ...}}  (decode to reply; previous round)
//
// ref: openpi src/openpi/serving/websocket_policy_server.py, src/openpi/policies/policy.py
#pragma once

#include <string>

#include "serve/batcher.h"
#include "serve/obs_map.h"
#include "serve/websocket_server.h"

namespace fibertune::serve {

class PolicyService : public Handler {
 public:
  PolicyService(ObsMap map, PolicyInputs inputs, Batcher& batcher);
  void handle(Request request, Respond respond) override;

 private:
  ObsMap map_;
  PolicyInputs inputs_;
  Batcher& batcher_;
};

// The reply frame for `reply` (openpi's keys; timings in milliseconds).
std::string encode_reply(const PolicyReply& reply, double server_infer_ms, std::optional<double> prev_total_ms);

// The actions of a reply frame: [horizon, action_dim] as floats (any float dtype), with its
// shape. Throws fibertune::Error on a frame without a 2-D "actions" array.
NdArray reply_actions(const Message& reply);

}  // namespace fibertune::serve
