// fibertune: fine-tune vision-language-action policies with the FiberTune objective.
#include <c10/util/Exception.h>
#include <fmt/format.h>

#include <cstdio>
#include <string>

#include "commands.h"
#include "core/error.h"
#include "core/limits.h"
#include "core/log.h"
#include "nn/runtime.h"

namespace {

// Errors reach the user as a single line: LibTorch's messages carry backtraces and notes on
// later lines, which say nothing to someone who passed a wrong file.
std::string first_line(std::string message) {
  const auto end = message.find('\n');
  if (end != std::string::npos) message.resize(end);
  return message;
}

// A message may quote names from a file: control characters are shown escaped (core/log.h).
int report(const std::string& message) {
  fmt::print(stderr, "fibertune: error: {}\n", fibertune::printable(first_line(message)));
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  fibertune::adopt_idle_wait_policies(argv);  // may re-execute the program once (nn/runtime.h)
  // Stage lines on stdout and progress and log lines on stderr keep their order in a log file:
  // a pipe would otherwise hold stdout back in a full buffer until exit.
  std::setvbuf(stdout, nullptr, _IOLBF, BUFSIZ);
  CLI::App app{"fibertune: fine-tune VLA robot policies with the FiberTune objective", "fibertune"};
  app.require_subcommand(1);
  app.failure_message([](const CLI::App*, const CLI::Error& e) {
    return "fibertune: error: " + first_line(e.what()) + " (see --help)\n";
  });
  int threads = 0;
  app.add_option("--threads", threads, "LibTorch/BLAS threads (0: the cores other work leaves idle)")
      ->capture_default_str();
  int blas_threads = 0;
  app.add_option("--blas-threads", blas_threads, "OpenBLAS threads (0: as --threads)")->capture_default_str();
  // fibertune's version and git revision, LibTorch's, and whether CUDA and OpenBLAS are in.
  app.set_version_flag("--version", [] { return fibertune::runtime_summary(); });
  app.add_option_function<std::vector<std::string>>(
         "--limit",
         [](const std::vector<std::string>& assignments) {
           for (const auto& a : assignments) fibertune::set_limit(a);
         },
         "NAME=N: raise a limit on what an input file may make fibertune allocate (core/limits.h; "
         "repeatable; children inherit it through FIBERTUNE_LIMITS)")
      ->take_all()
      ->allow_extra_args(false);

  fibertune::cli::Action action;
  fibertune::cli::register_objective(app, action);
  fibertune::cli::register_diagnose(app, action);
  fibertune::cli::register_dataset(app, action);
  fibertune::cli::register_model(app, action);
  fibertune::cli::register_model_bench(app, action);
  fibertune::cli::register_model_dump(app, action);
  fibertune::cli::register_model_config(app, action);
  fibertune::cli::register_sim(app, action);
  fibertune::cli::register_eval(app, action);
  fibertune::cli::register_train(app, action);
  fibertune::cli::register_export(app, action);
  fibertune::cli::register_demo(app, action);
  fibertune::cli::register_compare(app, action);
  fibertune::cli::register_serve(app, action);
  fibertune::cli::register_planned(app, action);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // CLI11 reports a mistyped command as a missing one; name what was typed instead.
    const auto extras = app.remaining();
    if (app.get_subcommands().empty() && !extras.empty() && e.get_exit_code() != 0)
      return report("unknown command '" + extras.front() + "' (see --help)");
    return app.exit(e);
  } catch (const std::exception& e) {
    return report(e.what());
  }
  try {
    fibertune::configure_runtime(threads, blas_threads);
    if (action) action();
    return 0;
  } catch (const c10::Error& e) {
    return report(e.what_without_backtrace());
  } catch (const std::exception& e) {
    return report(e.what());
  }
}
