#include "io/parquet/budget.h"

#include <limits>

namespace fibertune::parquet {

std::string Budget::placed(std::string_view what) const {
  return where_.empty() ? std::string(what) : detail::concat(where_, ": ", what);
}

void Budget::take(uint64_t bytes, std::string_view what) {
  if (bytes <= budget_.left()) {
    budget_.take(bytes, what);
    return;
  }
  // Only a refusal formats the place into its message: take() runs once per page or run of values.
  try {
    budget_.take(bytes, placed(what));
  } catch (const Error& e) {
    throw OverBudget(detail::concat("parquet: ", e.what()));
  }
}

void Budget::take(uint64_t count, uint64_t width, std::string_view what) {
  const bool overflows = width != 0 && count > std::numeric_limits<uint64_t>::max() / width;
  if (!overflows && count * width <= budget_.left()) {
    budget_.take(count * width, what);
    return;
  }
  const std::string sized = detail::concat(what, " (", count, " x ", width, " bytes)");
  if (overflows) throw OverBudget(detail::concat("parquet: ", file_, ": ", placed(sized), " overflows 64 bits"));
  take(count * width, sized);
}

}  // namespace fibertune::parquet
