// The ablation variants of the paper (Table 4) as data: which auxiliary terms are active and
// whether they act on the probe-filtered residual R_pf or on the full tokens R.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace fibertune {

enum class Variant {
  kBaseline,            // task loss only; adds nothing to the graph
  kFullTokenAlign,      // BlindVLA-style: teacher alignment on R, no probe (Appendix B.7)
  kFullTokenAlignRank,  // alignment and rank prior on R, no probe
  kResidualAlign,       // alignment on R_pf
  kResidualRank,        // rank prior on R_pf, no teacher
  kFiberTune,           // alignment and rank prior on R_pf (Eq. 8)
};

struct VariantSpec {
  bool align = false;   // L_align (Eq. 6) is active
  bool rank = false;    // L_rank (Eq. 7) is active
  bool filter = false;  // terms act on R_pf = R (I - P) (Eq. 5); needs the online probe
  bool any() const { return align || rank; }
  bool needs_teacher() const { return align; }
};

VariantSpec variant_spec(Variant variant);

// Names as used on the command line and in configs: baseline, full_token_align,
// full_token_align_rank, residual_align, residual_rank, fibertune.
std::string_view variant_name(Variant variant);
Variant parse_variant(std::string_view name);  // throws naming the valid choices
const std::vector<Variant>& all_variants();

}  // namespace fibertune
