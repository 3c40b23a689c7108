#include "serve/policy_service.h"

#include <chrono>
#include <exception>

#include "core/error.h"

namespace fibertune::serve {

PolicyService::PolicyService(ObsMap map, PolicyInputs inputs, Batcher& batcher)
    : map_(std::move(map)), inputs_(std::move(inputs)), batcher_(batcher) {}

void PolicyService::handle(Request request, Respond respond) {
  const auto start = std::chrono::steady_clock::now();
  PolicyQuery query;
  try {
    query = policy_query(decode_message(request.frame), map_, inputs_);
  } catch (const std::exception& e) {
    return respond({{}, e.what()});
  }
  batcher_.submit(std::move(query), [start, prev = request.prev_total_ms, respond](PolicyReply reply) {
    if (!reply.error.empty()) return respond({{}, reply.error});
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    respond({encode_reply(reply, ms, prev), {}});
  });
}

std::string encode_reply(const PolicyReply& reply, double server_infer_ms, std::optional<double> prev_total_ms) {
  Packer p;
  p.map(3);
  p.key("actions").array(float32_array({reply.horizon, reply.action_dim}, reply.actions.data()));
  p.key("policy_timing").map(1).key("infer_ms").real(reply.infer_ms);
  p.key("server_timing").map(prev_total_ms ? 2 : 1).key("infer_ms").real(server_infer_ms);
  if (prev_total_ms) p.key("prev_total_ms").real(*prev_total_ms);
  return p.take();
}

NdArray reply_actions(const Message& reply) {
  const auto it = reply.find("actions");
  check(it != reply.end(), "serve client: the reply has no 'actions'");
  const auto* a = std::get_if<NdArray>(&it->second);
  check(a != nullptr && a->shape.size() == 2 && a->shape[0] >= 1 && a->shape[1] >= 1,
        "serve client: the reply's 'actions' is not a [horizon, action_dim] array");
  NdArray out{"<f4", a->shape, {}};
  const auto values = to_floats(*a, "actions");
  out.data.assign(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(float));
  return out;
}

}  // namespace fibertune::serve
