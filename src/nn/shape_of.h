// A tensor's shape for an error message: "[2, 3]" (core/shape_text.h), or "undefined".
#pragma once

#include <torch/torch.h>

#include <string>

#include "core/shape_text.h"

namespace fibertune {

inline std::string shape_of(const torch::Tensor& t) {
  if (!t.defined()) return "undefined";
  const auto sizes = t.sizes();
  return shape_text({sizes.data(), sizes.size()});
}

}  // namespace fibertune
