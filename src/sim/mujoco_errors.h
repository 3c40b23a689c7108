// MuJoCo reports fatal errors through mju_error, whose default handler prints and exits the
// process. This installs a handler that throws fibertune::Error instead (MuJoCo is built with
// unwind tables, so the exception crosses its C frames), so a bad model or a failed render
// context is one error line, not an exit.
#pragma once

namespace fibertune::sim {

// Idempotent and thread-safe; MuJoCo's handlers are process-wide.
void install_mujoco_error_handler();

}  // namespace fibertune::sim
