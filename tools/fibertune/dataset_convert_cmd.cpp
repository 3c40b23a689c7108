// `fibertune dataset convert`: LIBERO HDF5, CALVIN npz folders and LeRobot v2.1 datasets to
// LeRobot v3.0.
#include "commands.h"

namespace fibertune::cli {

void register_dataset_convert(CLI::App& dataset, Action& action) {
  add_planned(dataset, "convert", "Convert LIBERO, CALVIN or LeRobot v2.1 to LeRobot v3.0", action);
}

}  // namespace fibertune::cli
