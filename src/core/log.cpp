#include "core/log.h"

#include <atomic>
#include <cstdlib>
#include <cstdio>
#include <mutex>
#include <string>

namespace fibertune {
namespace {

LogLevel level_from_environment() {
  const char* value = std::getenv("FIBERTUNE_LOG_LEVEL");
  if (value == nullptr) return LogLevel::kInfo;
  const std::string v(value);
  if (v == "debug") return LogLevel::kDebug;
  if (v == "warn") return LogLevel::kWarn;
  if (v == "error") return LogLevel::kError;
  if (v == "quiet") return LogLevel::kQuiet;
  return LogLevel::kInfo;
}

std::atomic<LogLevel>& current_level() {
  static std::atomic<LogLevel> level{level_from_environment()};
  return level;
}

}  // namespace

void set_log_level(LogLevel level) { current_level() = level; }
LogLevel log_level() { return current_level(); }

void log_message(LogLevel level, std::string_view message) {
  static std::mutex mutex;
  static const char* const kTags[] = {"debug", "info", "warn", "error"};
  std::lock_guard<std::mutex> lock(mutex);
  std::fprintf(stderr, "[%s] %.*s\n", kTags[static_cast<int>(level)],
               static_cast<int>(message.size()), message.data());
}

}  // namespace fibertune
