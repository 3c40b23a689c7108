// JSON Lines files (metrics.jsonl) for the tests that read them; apart from test_support.h so
// that the other tests do not parse nlohmann/json.hpp.
#pragma once

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace fibertune::testing {

// The JSON values of a JSON Lines file, blank lines skipped.
inline std::vector<nlohmann::json> read_jsonl(const std::filesystem::path& path) {
  std::vector<nlohmann::json> rows;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line))
    if (!line.empty()) rows.push_back(nlohmann::json::parse(line));
  return rows;
}

}  // namespace fibertune::testing
