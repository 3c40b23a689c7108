#include "sim/mujoco_errors.h"

#include <mujoco/mujoco.h>

#include <mutex>
#include <string>

#include "core/error.h"
#include "core/log.h"

namespace fibertune::sim {
namespace {

void throw_error(const char* message) { fail("MuJoCo: ", message); }
void log_warning(const char* message) { log_warn("MuJoCo: ", message); }

}  // namespace

void install_mujoco_error_handler() {
  static std::once_flag once;
  std::call_once(once, [] {
    mju_user_error = throw_error;
    mju_user_warning = log_warning;
  });
}

}  // namespace fibertune::sim
