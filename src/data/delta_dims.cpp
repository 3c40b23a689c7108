#include "data/delta_dims.h"

#include <set>

#include "core/error.h"

namespace fibertune {

void check_delta_dims(const std::vector<int64_t>& dims, int64_t action_dim, int64_t state_dim,
                      const std::string& what) {
  std::set<int64_t> seen;
  for (const int64_t j : dims) {
    check(j >= 0 && j < action_dim && j < state_dim, what, ": dimension ", j, " is outside the action (", action_dim,
          " values) or the state (", state_dim, " values)");
    check(seen.insert(j).second, what, ": dimension ", j, " is listed twice");
  }
}

}  // namespace fibertune
