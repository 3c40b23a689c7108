#include "core/json_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <unordered_set>

#include "core/error.h"

namespace fibertune {
namespace {

using Json = nlohmann::json;

// "[json.exception.parse_error.101] parse error at ..." -> "parse error at ...", shortened.
std::string describe(const std::string& what) {
  std::string message = what;
  if (const auto close = message.find("] "); close != std::string::npos) message.erase(0, close + 2);
  constexpr size_t kMaxLength = 200;
  if (message.size() > kMaxLength) message = message.substr(0, kMaxLength) + "...";
  return message;
}

// Validates structure without building the document: depth, and duplicate keys when asked.
// Returning false stops nlohmann's parser at once; `problem` says why.
class LimitChecker final : public nlohmann::json_sax<Json> {
 public:
  explicit LimitChecker(const JsonLimits& limits) : limits_(limits) {}
  std::string problem;

  bool null() override { return true; }
  bool boolean(bool) override { return true; }
  bool number_integer(number_integer_t) override { return true; }
  bool number_unsigned(number_unsigned_t) override { return true; }
  bool number_float(number_float_t, const string_t&) override { return true; }
  bool string(string_t&) override { return true; }
  bool binary(binary_t&) override { return true; }
  bool start_object(std::size_t) override {
    if (limits_.reject_duplicate_keys) open_keys_.emplace_back();
    return enter();
  }
  bool key(string_t& k) override {
    if (limits_.reject_duplicate_keys && !open_keys_.back().insert(k).second) {
      problem = "duplicate key '" + k.substr(0, 120) + "'";
      return false;
    }
    return true;
  }
  bool end_object() override {
    if (limits_.reject_duplicate_keys) open_keys_.pop_back();
    --depth_;
    return true;
  }
  bool start_array(std::size_t) override { return enter(); }
  bool end_array() override {
    --depth_;
    return true;
  }
  bool parse_error(std::size_t, const std::string&, const nlohmann::detail::exception& e) override {
    problem = "not valid JSON: " + describe(e.what());
    return false;
  }

 private:
  bool enter() {
    if (++depth_ <= limits_.max_depth) return true;
    problem = "nests deeper than " + std::to_string(limits_.max_depth) + " levels" + limit_hint("json_max_depth");
    return false;
  }

  const JsonLimits& limits_;
  uint64_t depth_ = 0;
  std::vector<std::unordered_set<std::string>> open_keys_;
};

}  // namespace

Json parse_json(std::string_view text, const std::string& label, const JsonLimits& limits) {
  check(text.size() <= limits.max_bytes, label, ": ", text.size(), " bytes, over the limit of ", limits.max_bytes);
  LimitChecker checker(limits);
  if (!Json::sax_parse(text.begin(), text.end(), &checker)) {
    fail(label, ": ", checker.problem.empty() ? std::string("not valid JSON") : checker.problem);
  }
  try {
    return Json::parse(text.begin(), text.end());
  } catch (const Json::exception& e) {  // not expected after the SAX pass accepted the text
    fail(label, ": not valid JSON: ", describe(e.what()));
  }
}

std::string read_bounded_file(const std::filesystem::path& path, uint64_t max_bytes) {
  // O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer forever.
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  check(fd >= 0, path.string(), ": cannot open: ", std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    fail(path.string(), ": not a regular file");
  }
  const auto size = static_cast<uint64_t>(st.st_size);
  if (size > max_bytes) {
    ::close(fd);
    fail(path.string(), ": ", size, " bytes, over the limit of ", max_bytes, " for this file");
  }
  std::string text(size, '\0');
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::read(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int read_errno = errno;
      ::close(fd);
      fail(path.string(), ": cannot read: ", n == 0 ? "the file shrank while being read" : std::strerror(read_errno));
    }
    done += static_cast<size_t>(n);
  }
  ::close(fd);
  return text;
}

Json read_json_file(const std::filesystem::path& path, const JsonLimits& limits) {
  return parse_json(read_bounded_file(path, limits.max_bytes), path.string(), limits);
}

std::vector<Json> read_jsonl_file(const std::filesystem::path& path, const JsonLimits& limits) {
  const std::string text = read_bounded_file(path, limits.max_bytes);
  std::vector<Json> out;
  size_t begin = 0;
  for (int64_t number = 1; begin < text.size(); ++number) {
    size_t end = text.find('\n', begin);
    if (end == std::string::npos) end = text.size();
    const std::string_view line(text.data() + begin, end - begin);
    begin = end + 1;
    if (line.find_first_not_of(" \t\r") == std::string_view::npos) continue;
    const std::string label = path.string() + ": line " + std::to_string(number);
    out.push_back(parse_json(line, label, limits));
    check(out.back().is_object(), label, ": expected a JSON object");
  }
  return out;
}

}  // namespace fibertune
