// libFuzzer harness for the run configuration (src/core/config.cpp): TOML documents and
// key=value overrides against one field of every bindable type. The first input byte picks
// the source (even: a TOML document, odd: newline-separated overrides), the rest is its text.
// Every input must either load or fail with fibertune::Error; any other exception (which
// escapes and aborts), a crash, a sanitizer report or a broken invariant (which traps) is a
// bug. The invariant: what loaded is written out by to_toml() as a document that reads back
// into fresh defaults as the same values (to_toml() of the reread config is the same text).
// Seeds (fuzz/config_seeds) are hand-written: a 0x00 byte and a TOML document, or a 0x01 byte
// and overrides, one per line.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "core/config.h"
#include "core/error.h"

namespace {

enum class Mode { kA, kB, kC };

struct Fields {
  bool flag = false;
  int count = 3;
  int64_t steps = 6000;
  uint64_t seed = 1000;
  double lr = 5e-5;
  std::string name = "pi05";
  std::filesystem::path output = "runs";
  std::vector<std::string> cameras = {"top"};
  std::vector<int64_t> ids = {1};
  Mode mode = Mode::kA;
  int64_t batch = 8;
};

void bind(fibertune::Config& config, Fields& f) {
  config.bind("flag", f.flag, "root key");
  config.bind("train.count", f.count, "");
  config.bind("train.steps", f.steps, "");
  config.bind("train.seed", f.seed, "");
  config.bind("optim.lr", f.lr, "");
  config.bind("policy.name", f.name, "");
  config.bind("train.output_dir", f.output, "");
  config.bind("data.camera_keys", f.cameras, "");
  config.bind("data.episodes", f.ids, "");
  config.bind_enum("objective.mode", f.mode, {{"a", Mode::kA}, {"b", Mode::kB}, {"c-c", Mode::kC}}, "");
  config.bind("data.loader.batch_size", f.batch, "");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::string_view text(reinterpret_cast<const char*>(data) + 1, size - 1);
  Fields fields;
  fibertune::Config config;
  bind(config, fields);
  try {
    if (data[0] % 2 == 0) {
      config.load_string(text, "fuzz.toml");
    } else {
      for (size_t start = 0; start <= text.size();) {
        const size_t end = std::min(text.find('\n', start), text.size());
        config.set(text.substr(start, end - start));
        start = end + 1;
      }
    }
  } catch (const fibertune::Error&) {
    return 0;
  }
  const std::string written = config.to_toml();
  Fields fresh;
  fibertune::Config reread;
  bind(reread, fresh);
  try {
    reread.load_string(written, "resolved.toml");
  } catch (const fibertune::Error&) {
    __builtin_trap();  // to_toml() wrote something its own reader refuses
  }
  if (reread.to_toml() != written) __builtin_trap();
  return 0;
}
