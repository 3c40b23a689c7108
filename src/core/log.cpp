#include "core/log.h"

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <string>

#include <fmt/format.h>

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

bool is_control(unsigned char c) { return c < 0x20 || c == 0x7f; }

}  // namespace

std::string printable(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (size_t i = 0; i < text.size(); ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    const bool c1 = c == 0xc2 && i + 1 < text.size() && static_cast<unsigned char>(text[i + 1]) >= 0x80 &&
                    static_cast<unsigned char>(text[i + 1]) <= 0x9f;
    if (!is_control(c) && !c1) {
      out += text[i];
      continue;
    }
    const unsigned char shown = c1 ? static_cast<unsigned char>(text[++i]) : c;
    out += fmt::format("\\x{:02x}", shown);
  }
  return out;
}

void set_log_level(LogLevel level) { current_level() = level; }
LogLevel log_level() { return current_level(); }

void log_message(LogLevel level, std::string_view message) {
  static std::mutex mutex;
  static const char* const kTags[] = {"debug", "info", "warn", "error"};
  std::lock_guard<std::mutex> lock(mutex);
  const std::string shown = printable(message);
  fmt::print(stderr, "[{}] {}\n", kTags[static_cast<int>(level)], shown);
}

}  // namespace fibertune
