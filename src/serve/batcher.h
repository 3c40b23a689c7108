// Inference off the network threads: queries wait in one queue; each worker takes up to
// max_batch of them (waiting at most batch_timeout for the batch to fill once the first has
// arrived), runs them through the policy together and hands every query its own reply.
//
//   network thread: submit(query, done) -> returns at once
//   worker thread:  infer([q0, q1, ...]) -> done(reply_i) for each
//
// Each worker owns one BatchPolicy (a replica of the model), so workers never share a module.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "serve/obs_map.h"

namespace fibertune::serve {

// One query's answer: [horizon, action_dim] actions in the environment's units, or an error.
struct PolicyReply {
  std::vector<float> actions;
  int64_t horizon = 0;
  int64_t action_dim = 0;
  double infer_ms = 0;  // the policy's own time for the batch this query ran in
  std::string error;    // non-empty: the query failed
};

class BatchPolicy {
 public:
  virtual ~BatchPolicy() = default;
  // One reply per query, in order. May throw fibertune::Error: every query of the batch then
  // fails with its message.
  virtual std::vector<PolicyReply> infer(const std::vector<const PolicyQuery*>& queries) = 0;
};

struct BatcherOptions {
  int64_t max_batch = 1;
  std::chrono::milliseconds batch_timeout{0};
};

class Batcher {
 public:
  using Done = std::function<void(PolicyReply)>;

  // One worker thread per policy.
  Batcher(std::vector<std::unique_ptr<BatchPolicy>> policies, const BatcherOptions& options);
  // Finishes every queued query, then joins the workers.
  ~Batcher();
  Batcher(const Batcher&) = delete;
  Batcher& operator=(const Batcher&) = delete;

  // Queues `query`; `done` is called once, on a worker thread.
  void submit(PolicyQuery query, Done done);

 private:
  struct Job {
    PolicyQuery query;
    Done done;
  };
  void work(BatchPolicy& policy);
  std::vector<Job> next_batch();

  BatcherOptions options_;
  std::vector<std::unique_ptr<BatchPolicy>> policies_;
  std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<Job> queue_;
  bool stopping_ = false;
  std::vector<std::thread> workers_;
};

}  // namespace fibertune::serve
