// Errors with context.
//
// Every failure a user can cause (a bad file, a wrong tensor shape, an unknown option) is
// reported as a fibertune::Error whose message is one self-contained line naming the file,
// field or tensor and what was expected. The CLI prints what() and exits non-zero; nothing
// in the library calls abort() on user input.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace fibertune {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

namespace detail {
template <typename... Args>
std::string concat(Args&&... args) {
  std::ostringstream out;
  (out << ... << std::forward<Args>(args));
  return out.str();
}
}  // namespace detail

// Throws fibertune::Error with the streamed arguments as its message.
template <typename... Args>
[[noreturn]] void fail(Args&&... args) {
  throw Error(detail::concat(std::forward<Args>(args)...));
}

// Throws fibertune::Error unless cond holds.
template <typename... Args>
void check(bool cond, Args&&... args) {
  if (!cond) fail(std::forward<Args>(args)...);
}

}  // namespace fibertune
