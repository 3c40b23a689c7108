#include "serve/batcher.h"

#include <exception>

#include "core/error.h"

namespace fibertune::serve {

Batcher::Batcher(std::vector<std::unique_ptr<BatchPolicy>> policies, const BatcherOptions& options)
    : options_(options), policies_(std::move(policies)) {
  check(!policies_.empty(), "serve: the batcher needs at least one policy");
  check(options_.max_batch >= 1, "serve: --max-batch must be >= 1, got ", options_.max_batch);
  for (auto& p : policies_) workers_.emplace_back([this, policy = p.get()] { work(*policy); });
}

Batcher::~Batcher() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  ready_.notify_all();
  for (auto& w : workers_) w.join();
}

void Batcher::submit(PolicyQuery query, Done done) {
  {
    std::lock_guard lock(mutex_);
    queue_.push_back({std::move(query), std::move(done)});
  }
  ready_.notify_one();
}

// Up to max_batch jobs; empty once stopping with nothing queued. A batch waits for company at
// most batch_timeout after its first job is seen (queued jobs are taken at once).
std::vector<Batcher::Job> Batcher::next_batch() {
  std::unique_lock lock(mutex_);
  ready_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
  if (queue_.empty()) return {};
  if (options_.max_batch > 1 && options_.batch_timeout.count() > 0) {
    const auto deadline = std::chrono::steady_clock::now() + options_.batch_timeout;
    ready_.wait_until(lock, deadline,
                      [&] { return stopping_ || static_cast<int64_t>(queue_.size()) >= options_.max_batch; });
  }
  std::vector<Job> batch;
  while (!queue_.empty() && static_cast<int64_t>(batch.size()) < options_.max_batch) {
    batch.push_back(std::move(queue_.front()));
    queue_.pop_front();
  }
  return batch;
}

void Batcher::work(BatchPolicy& policy) {
  for (;;) {
    std::vector<Job> batch = next_batch();
    if (batch.empty()) return;
    std::vector<const PolicyQuery*> queries;
    for (const auto& job : batch) queries.push_back(&job.query);
    std::vector<PolicyReply> replies;
    std::string error;
    try {
      replies = policy.infer(queries);
      if (replies.size() != batch.size()) error = "serve: the policy returned a wrong number of replies";
    } catch (const std::exception& e) {
      error = e.what();
    }
    for (size_t i = 0; i < batch.size(); ++i) {
      PolicyReply reply = error.empty() ? std::move(replies[i]) : PolicyReply{};
      if (!error.empty()) reply.error = error;
      batch[i].done(std::move(reply));
    }
  }
}

}  // namespace fibertune::serve
