// Minimal levelled logging to stderr. Results go to stdout; diagnostics and progress go here,
// so `fibertune ... --json > out.json` stays machine-readable.
#pragma once

#include <string>
#include <string_view>

#include "core/error.h"

namespace fibertune {

// The text with control characters (C0, DEL, and UTF-8-encoded C1) written as \xNN, so that a
// name from a file cannot move the cursor or recolour the terminal when printed. Log lines and
// the CLI's error line pass through it.
std::string printable(std::string_view text);

enum class LogLevel { kDebug = 0, kInfo = 1, kWarn = 2, kError = 3, kQuiet = 4 };

// Messages below `level` are dropped. The default is kInfo, or FIBERTUNE_LOG_LEVEL
// (debug|info|warn|error|quiet) from the environment at the first call.
void set_log_level(LogLevel level);
LogLevel log_level();

void log_message(LogLevel level, std::string_view message);

template <typename... Args>
void log_info(Args&&... args) {
  if (log_level() <= LogLevel::kInfo) log_message(LogLevel::kInfo, detail::concat(std::forward<Args>(args)...));
}
template <typename... Args>
void log_warn(Args&&... args) {
  if (log_level() <= LogLevel::kWarn) log_message(LogLevel::kWarn, detail::concat(std::forward<Args>(args)...));
}
template <typename... Args>
void log_debug(Args&&... args) {
  if (log_level() <= LogLevel::kDebug) log_message(LogLevel::kDebug, detail::concat(std::forward<Args>(args)...));
}

}  // namespace fibertune
