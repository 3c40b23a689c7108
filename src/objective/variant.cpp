#include "objective/variant.h"

#include "core/error.h"

namespace fibertune {

VariantSpec variant_spec(Variant variant) {
  switch (variant) {
    case Variant::kBaseline: return {};
    case Variant::kFullTokenAlign: return {.align = true, .rank = false, .filter = false};
    case Variant::kFullTokenAlignRank: return {.align = true, .rank = true, .filter = false};
    case Variant::kResidualAlign: return {.align = true, .rank = false, .filter = true};
    case Variant::kResidualRank: return {.align = false, .rank = true, .filter = true};
    case Variant::kFiberTune: return {.align = true, .rank = true, .filter = true};
  }
  fail("unknown variant");
}

std::string_view variant_name(Variant variant) {
  switch (variant) {
    case Variant::kBaseline: return "baseline";
    case Variant::kFullTokenAlign: return "full_token_align";
    case Variant::kFullTokenAlignRank: return "full_token_align_rank";
    case Variant::kResidualAlign: return "residual_align";
    case Variant::kResidualRank: return "residual_rank";
    case Variant::kFiberTune: return "fibertune";
  }
  fail("unknown variant");
}

const std::vector<Variant>& all_variants() {
  static const std::vector<Variant> kAll = {Variant::kBaseline,           Variant::kFullTokenAlign,
                                            Variant::kFullTokenAlignRank, Variant::kResidualAlign,
                                            Variant::kResidualRank,       Variant::kFiberTune};
  return kAll;
}

Variant parse_variant(std::string_view name) {
  std::string choices;
  for (Variant v : all_variants()) {
    if (variant_name(v) == name) return v;
    choices += (choices.empty() ? "" : ", ") + std::string(variant_name(v));
  }
  fail("unknown variant '", name, "' (expected one of: ", choices, ")");
}

}  // namespace fibertune
