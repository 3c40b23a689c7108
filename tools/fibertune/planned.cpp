// Subcommands whose pipelines are not part of this build yet. They are listed (with --help)
// so the command line is stable, and they fail with one clear line instead of doing nothing.
#include <string>
#include <vector>

#include "commands.h"
#include "core/error.h"

namespace fibertune::cli {

void register_planned(CLI::App& app, Action& action) {
  struct Planned {
    const char* name;
    const char* help;
  };
  static const std::vector<Planned> kPlanned = {
      {"report", "Render the paper's tables and charts from run outputs"},
  };
  for (const auto& p : kPlanned) add_planned(app, p.name, p.help, action);
}

void add_planned(CLI::App& parent, const std::string& name, const std::string& help, Action& action) {
  auto* sub = parent.add_subcommand(name, help + " (not available in this version)");
  sub->allow_extras();
  std::string command = name;
  for (const CLI::App* up = &parent; up->get_parent() != nullptr; up = up->get_parent())
    command = up->get_name() + " " + command;
  sub->callback([&action, command] {
    action = [command] { fail("'fibertune ", command, "' is not available in this version yet"); };
  });
}

}  // namespace fibertune::cli
