#include "report/experiment_report.h"

#include <cmath>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "report/svg_chart.h"

namespace fibertune::report {
namespace {

using nlohmann::json;
using Rows = std::vector<std::vector<std::string>>;

const char* const kStages[] = {"contact", "lift", "success"};
const char* const kStageNames[] = {"contact", "lift", "task success"};

// `v` by a format spec chosen at run time, e.g. "{:.4g}" (a diagnostic row's).
std::string formatted(const char* spec, double v) { return fmt::format(fmt::runtime(spec), v); }

double number(const json& j, const char* key, double fallback = std::nan("")) {
  return j.is_object() && j.contains(key) && j[key].is_number() ? j[key].get<double>() : fallback;
}

// How the chunks were executed: "chunks replanned every 5 steps", or with temporal ensembling
// "a chunk queried every 5 steps, each step executing ACT's temporal ensemble (coefficient
// 0.01) of every chunk covering it" (reports written before that existed have no coefficient).
std::string execution_phrase(const json& e) {
  const std::string every = fmt::format("{:g}", number(e, "replan_steps"));
  if (std::isnan(number(e, "temporal_ensemble"))) return "chunks replanned every " + every + " steps";
  return "a chunk queried every " + every + " steps, each step executing ACT's temporal ensemble (coefficient " +
         fmt::format("{:g}", number(e, "temporal_ensemble")) + ") of every chunk covering it";
}

const json& at(const json& j, const std::string& key) {
  static const json none;
  return j.is_object() && j.contains(key) ? j[key] : none;
}

struct ArmName {
  std::string key, label;
};

// The evaluated policies in report order: the base, then the fine-tuned arms.
std::vector<ArmName> arms(const json& doc) {
  std::vector<ArmName> out;
  for (const auto& a : at(doc, "arms")) out.push_back({a.value("key", ""), a.value("label", "")});
  return out;
}

std::string label_of(const json& doc, const std::string& key) {
  for (const auto& a : arms(doc))
    if (a.key == key) return a.label;
  return key;
}

int seeds(const json& doc) { return at(doc, "protocol").value("seeds", 1); }

// "k/n (p%) [lo, hi]" from a counts_json stage entry.
std::string rate_cell(const json& counts, const char* stage) {
  if (!counts.is_object() || !counts.contains(stage)) return "-";
  const auto& s = counts[stage];
  const auto n = counts.value("trials", 0);
  return std::to_string(s.value("count", 0)) + "/" + std::to_string(n) + " (" +
         fmt::format("{:.1f}", 100 * s.value("rate", 0.0)) + "%) [" +
         fmt::format("{:.1f}", 100 * s["wilson95"][0].get<double>()) + ", " +
         fmt::format("{:.1f}", 100 * s["wilson95"][1].get<double>()) + "]";
}

// A paired difference: the estimate, the seed-clustered bootstrap interval that decides it,
// Newcombe's interval and McNemar's p on the pooled pairs, and the verdict.
std::string difference_cell(const json& d) {
  if (!d.is_object() || !d.contains("difference")) return "-";
  const auto pp = [&](const char* key, int i) { return fmt::format("{:+.1f}", 100 * d[key][i].get<double>()); };
  std::string s = fmt::format("{:+.1f}", 100 * d["difference"].get<double>()) + " pp, bootstrap [" +
                  pp("bootstrap95", 0) + ", " + pp("bootstrap95", 1) + "], Newcombe [" + pp("newcombe95", 0) + ", " +
                  pp("newcombe95", 1) + "], p = " + fmt::format("{:.2g}", d["mcnemar_p"].get<double>());
  if (!d.value("resolved", false))
    s += ": no difference resolved";
  else if (d["mcnemar_p"].get<double>() >= 0.05)
    s += ": borderline, the exact test does not reject";
  return s;
}

const json& counts_of(const json& doc, const std::string& arm, const std::string& row) {
  const auto& e = at(at(doc, "eval"), arm);
  if (row == "in_distribution" || row == "all") return at(e, row);
  if (row == "held_out") return at(e, "held_out_pooled");
  return at(at(e, "per_condition"), row);
}

// A markdown or HTML table from rows of cells (the first row is the header).
std::string table(const Rows& rows, bool html) {
  std::string out;
  if (html) {
    out = "<table>\n";
    for (size_t r = 0; r < rows.size(); ++r) {
      out += "<tr>";
      for (const auto& c : rows[r]) out += (r ? "<td>" : "<th>") + escape_xml(c) + (r ? "</td>" : "</th>");
      out += "</tr>\n";
    }
    return out + "</table>\n";
  }
  for (size_t r = 0; r < rows.size(); ++r) {
    out += "|";
    for (const auto& c : rows[r]) out += " " + c + " |";
    out += "\n";
    if (r == 0) {
      out += "|";
      for (size_t i = 0; i < rows[r].size(); ++i) out += "---|";
      out += "\n";
    }
  }
  return out;
}

Rows behaviour_rows(const json& doc, const char* stage) {
  Rows rows = {{"condition"}};
  for (const auto& a : arms(doc)) rows[0].push_back(a.label);
  std::vector<std::pair<std::string, std::string>> lines;  // (row key, label)
  const auto& held = at(at(doc, "protocol"), "evaluation")["held_out"];
  for (const auto& c : at(at(doc, "protocol"), "evaluation")["colors"]) {
    const auto name = c.get<std::string>();
    const bool is_held = held.is_array() && std::find(held.begin(), held.end(), c) != held.end();
    lines.push_back({name, name + (is_held ? " (held out)" : "")});
  }
  lines.push_back({"in_distribution", "in-distribution, pooled"});
  lines.push_back({"held_out", "held-out, pooled"});
  for (const auto& [key, label] : lines) {
    std::vector<std::string> row = {label};
    for (const auto& a : arms(doc)) row.push_back(rate_cell(counts_of(doc, a.key, key), stage));
    rows.push_back(row);
  }
  return rows;
}

Rows difference_rows(const json& doc, const char* stage) {
  Rows rows = {{"paired difference", "in-distribution", "held-out"}};
  for (const auto& [key, paired] : at(doc, "paired").items())
    rows.push_back({label_of(doc, key) + " - Baseline", difference_cell(at(at(paired, "in_distribution"), stage)),
                    difference_cell(at(at(paired, "held_out"), stage))});
  return rows;
}

// Task success per seed (in-distribution / held-out), so that a pooled rate can be seen to rest
// on every seed or on one.
Rows per_seed_rows(const json& doc) {
  Rows rows = {{"seed"}};
  for (const auto& a : arms(doc)) rows[0].push_back(a.label);
  for (int s = 0; s < seeds(doc); ++s) {
    std::vector<std::string> row = {std::to_string(s + 1)};
    for (const auto& a : arms(doc)) {
      const auto& per = at(at(doc, "eval_per_seed"), a.key);
      if (!per.is_array() || static_cast<int>(per.size()) <= s) {
        row.push_back("-");
        continue;
      }
      const auto cell = [&](const char* split) {
        const auto& c = at(per[static_cast<size_t>(s)], split);
        return std::to_string(at(c, "success").value("count", 0)) + "/" + std::to_string(c.value("trials", 0));
      };
      row.push_back(cell("in_distribution") + ", " + cell("held_out_pooled"));
    }
    rows.push_back(row);
  }
  return rows;
}

// Mean and sample standard deviation of `value(object)` over an arm's per-seed diagnostics.
std::pair<double, double> mean_sd(const json& per_seed, double (*value)(const json&)) {
  double sum = 0, sq = 0;
  int n = 0;
  for (const auto& d : per_seed) {
    const double v = value(d);
    if (std::isfinite(v)) sum += v, sq += v * v, ++n;
  }
  if (n == 0) return {std::nan(""), std::nan("")};
  const double mean = sum / n;
  return {mean, n > 1 ? std::sqrt(std::max(0.0, (sq - n * mean * mean) / (n - 1))) : std::nan("")};
}

std::string mean_sd_cell(const json& per_seed, double (*value)(const json&), const char* format) {
  const auto [mean, sd] = mean_sd(per_seed, value);
  if (!std::isfinite(mean)) return "-";
  return formatted(format, mean) + (std::isfinite(sd) ? " ± " + formatted(format, sd) : "");
}

double decodability(const json& d) {
  return d.is_object() && d.contains("color_decodability") ? number(d["color_decodability"], "tokens") : std::nan("");
}

struct DiagnosticRow {
  const char* label;
  double (*value)(const json&);
  const char* format;
};

const DiagnosticRow kDiagnostics[] = {
    {"action probe R^2 (cross-fit)", [](const json& d) { return number(d, "probe_r2"); }, "{:.4g}"},
    {"residual CKA with the teacher", [](const json& d) { return number(d, "residual_cka"); }, "{:.4g}"},
    {"residual effective rank", [](const json& d) { return number(d, "residual_effective_rank"); }, "{:.4g}"},
    {"full-token CKA with the teacher", [](const json& d) { return number(d, "full_token_cka"); }, "{:.4g}"},
    {"full-token effective rank", [](const json& d) { return number(d, "full_token_effective_rank"); }, "{:.4g}"},
    {"H_shape", [](const json& d) { return number(d, "h_shape"); }, "{:.4g}"},
    {"colour decodability (linear probe, all hues)", decodability, "{:.3f}"},  // the label gains the chance level
};

// t_{0.975} with n - 1 degrees of freedom, n = 2 .. 31 (then the normal's 1.96).
double t975(int n) {
  static const double kT[] = {12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
                              2.201,  2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
                              2.080,  2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042};
  return n - 2 < static_cast<int>(std::size(kT)) ? kT[n - 2] : 1.96;
}

// arm - Baseline for one diagnostic, paired by seed (the two runs of a seed saw the same batches
// and noise): the mean difference with a t 95% interval over the seeds, "no difference
// resolved" when it covers 0. One seed gives no interval.
std::string paired_diagnostic_cell(const json& arm, const json& baseline, double (*value)(const json&),
                                   const char* format) {
  std::vector<double> d;
  for (size_t s = 0; arm.is_array() && baseline.is_array() && s < std::min(arm.size(), baseline.size()); ++s) {
    const double x = value(arm[s]) - value(baseline[s]);
    if (std::isfinite(x)) d.push_back(x);
  }
  if (d.size() < 2) return "-";
  const int n = static_cast<int>(d.size());
  double mean = 0, var = 0;
  for (double x : d) mean += x / n;
  for (double x : d) var += (x - mean) * (x - mean) / (n - 1);
  const double half = t975(n) * std::sqrt(var / n);
  std::string out = (mean >= 0 ? "+" : "") + formatted(format, mean) + " [" + formatted(format, mean - half) + ", " +
                    formatted(format, mean + half) + "]";
  if (mean - half <= 0 && mean + half >= 0) out += ": no difference resolved";
  return out;
}

Rows diagnostic_rows(const json& doc) {
  Rows rows = {{"diagnostic"}};
  for (const auto& a : arms(doc)) rows[0].push_back(a.label);
  const auto& diagnostics = at(doc, "diagnostics");
  const bool paired = seeds(doc) > 1;
  if (paired)
    for (const auto& a : arms(doc))
      if (a.key != "base" && a.key != "baseline") rows[0].push_back(a.label + " - Baseline (paired over seeds)");
  const auto& base = at(diagnostics, "base");
  const double chance = base.is_array() && !base.empty() && base[0].contains("color_decodability")
                            ? number(base[0]["color_decodability"], "chance")
                            : std::nan("");
  for (const auto& d : kDiagnostics) {
    std::string label = d.label;
    if (d.value == decodability && std::isfinite(chance)) label += ", chance " + fmt::format("{:.3f}", chance);
    std::vector<std::string> row = {label};
    for (const auto& a : arms(doc)) row.push_back(mean_sd_cell(at(diagnostics, a.key), d.value, d.format));
    if (paired)
      for (const auto& a : arms(doc))
        if (a.key != "base" && a.key != "baseline")
          row.push_back(paired_diagnostic_cell(at(diagnostics, a.key), at(diagnostics, "baseline"), d.value, d.format));
    rows.push_back(row);
  }
  return rows;
}

// Mean of `key` over the last fifth of a run's logged rows.
double tail_mean(const json& rows, const char* key) {
  if (!rows.is_array() || rows.empty()) return std::nan("");
  const size_t from = rows.size() - std::max<size_t>(1, rows.size() / 5);
  double sum = 0;
  int n = 0;
  for (size_t i = from; i < rows.size(); ++i) {
    const double v = number(rows[i], key);
    if (std::isfinite(v)) sum += v, ++n;
  }
  return n ? sum / n : std::nan("");
}

// Sentences answering whether the setting has the paper's problem, from the measurements.
std::string premise(const json& doc) {
  const auto& base = at(at(doc, "diagnostics"), "base");
  const auto& tuned = at(at(doc, "diagnostics"), "baseline");
  const auto compare = [&](const std::string& what, double (*value)(const json&), const char* format) {
    const double b = mean_sd(base, value).first, t = mean_sd(tuned, value).first;
    if (!std::isfinite(b) || !std::isfinite(t)) return "- " + what + ": not measured.\n";
    if (formatted(format, b) == formatted(format, t))
      return "- Task-only fine-tuning left " + what + " unchanged at " + formatted(format, b) + ".\n";
    return "- Task-only fine-tuning " + std::string(t < b ? "lowered" : "raised") + " " + what + " from " +
           formatted(format, b) + " (base) to " + formatted(format, t) + " (Baseline" +
           (seeds(doc) > 1 ? ", mean over seeds" : "") + ").\n";
  };
  const double chance = base.is_array() && !base.empty() && base[0].contains("color_decodability")
                            ? number(base[0]["color_decodability"], "chance")
                            : std::nan("");
  std::string out =
      compare("the colour decodability of the hooked tokens" +
                  (std::isfinite(chance) ? " (chance " + fmt::format("{:.3f}", chance) + ")" : std::string()),
              decodability, "{:.3f}");
  out += compare("the residual CKA with the teacher", kDiagnostics[1].value, "{:.4f}");
  out += compare("the residual effective rank", kDiagnostics[2].value, "{:.3f}");
  out += "- Held-out green success: base " + rate_cell(counts_of(doc, "base", "held_out"), "success") + ", Baseline " +
         rate_cell(counts_of(doc, "baseline", "held_out"), "success") + "; Baseline - base " +
         difference_cell(at(at(at(at(doc, "paired_vs_base"), "baseline"), "held_out"), "success")) + ".\n";
  out += seeds(doc) > 1 ? "\nA change smaller than its interval is not a finding.\n"
                        : "\nOne seed and these trial counts: a change smaller than its interval is not a finding.\n";
  return out;
}

std::string arms_sentence(const json& doc) {
  std::string s;
  for (const auto& a : at(at(doc, "protocol"), "arms")) {
    s += (s.empty() ? "" : "; ") + a.value("label", "") + " (" + a.value("variant", "");
    if (number(a, "lambda_align", 0) > 0) s += ", lambda_align " + fmt::format("{:.4g}", number(a, "lambda_align"));
    if (number(a, "lambda_rank", 0) > 0) s += ", lambda_rank " + fmt::format("{:.4g}", number(a, "lambda_rank"));
    s += ")";
  }
  return s;
}

std::string protocol(const json& doc) {
  const auto& p = at(doc, "protocol");
  const auto& t = at(p, "target");
  const auto& tr = at(p, "training");
  const auto& e = at(p, "evaluation");
  const auto& d = at(p, "diagnostics");
  const auto count = [](const json& j, const char* key) { return std::to_string(j.value(key, int64_t{0})); };
  std::string out;
  out += "- Base policy: `" + p.value("base", "") +
         "` (pi05-mini pretrained on every block colour in the standard layout; assets/README.md).\n";
  out +=
      "- Teacher: `" + p.value("teacher", "") + "` (radio-tiny pretrained on labelled renders of the scene, frozen).\n";
  out += "- Target task: " + count(t, "episodes") + " scripted demonstrations, " + t.value("layout", "") +
         " layout (never in the base's data), colours " + t["colors"].dump() + ", 0 or 1 distractor, DART noise " +
         fmt::format("{:.1f}", number(t, "action_noise_deg", 0)) + " deg, seed " + count(t, "seed") + ".\n";
  out +=
      "- Arms: " + arms_sentence(doc) +
      ". The aux coefficients follow Table B.4's SO-101 row scaled so that rho_aux's tail lands in the paper's 3-6% band (configs/pi05_mini_pickplace.toml says how they were calibrated); a scaled arm is a sensitivity point.\n";
  out +=
      "- Fine-tuning: every arm starts from the base; within a seed all arms see the same batches in the same order and the same flow noise (checked below): " +
      count(tr, "steps") + " steps of " + count(tr, "batch_size") + " samples, learning rate " +
      fmt::format("{:.3g}", number(tr, "peak_lr")) + " -> " + fmt::format("{:.3g}", number(tr, "decay_lr")) +
      " (cosine, " + count(tr, "warmup_steps") + " warm-up steps), aux warm-up " + count(tr, "aux_warmup_steps") +
      " steps.\n";
  out += "- Seeds: " + std::to_string(seeds(doc)) + " (" + p.value("seeding", "") + ").\n";
  out +=
      "- Evaluation: " + count(e, "trials_per_color") +
      " paired trials per colour and seed (every policy meets the same initial states), " + e.value("layout", "") +
      " layout, " + count(e, "distractors") + " distractor(s), " + execution_phrase(e) +
      "; green held out. Rates pooled over seeds and trials with Wilson 95% intervals; each arm - Baseline over the paired trials with a seed-clustered paired bootstrap 95% interval (10,000 resamples: seeds, then trials within each) and Newcombe's interval and McNemar's exact p on the pooled pairs; \"no difference resolved\" unless both intervals exclude 0, \"borderline\" when they do but p >= 0.05.\n";
  out +=
      "- Diagnostics: " + count(d, "frames") + " frames evenly spaced over " + count(d, "episodes_per_color") +
      " demonstrations of each of the eight colours (green included), cross-fit action probe, the teacher's tokens of the same image; the policy reads a prompt without a colour word; colour decodability is a cross-fit linear probe for the block colour from each channel's maximum over the tokens. Fine-tuned arms: mean ± sd over seeds; with several seeds, each arm - Baseline paired by seed with a t 95% interval.\n";
  return out;
}

// Per fine-tuned arm: the last logged task and validation losses and residual CKA of the
// validation frames; the aux quantities as means over the last fifth of the logged steps.
Rows training_rows(const json& doc) {
  Rows rows = {{"arm", "final task loss", "validation loss", "rho_aux", "align cosine", "removed energy", "probe MSE",
                "validation residual CKA"}};
  for (const auto& a : arms(doc)) {
    if (a.key == "base") continue;
    const auto& r = at(at(doc, "training"), a.key);
    const auto last = [&](const char* key) {
      if (!r.is_array()) return std::string("-");
      for (auto it = r.rbegin(); it != r.rend(); ++it) {
        const double x = number(*it, key);
        if (std::isfinite(x)) return fmt::format("{:.4g}", x);
      }
      return std::string("-");
    };
    const auto tail = [&](const char* key) {
      const double x = tail_mean(r, key);
      return std::isfinite(x) ? fmt::format("{:.4g}", x) : std::string("-");
    };
    rows.push_back({a.label, last("task_loss"), last("val_task_loss"), tail("rho_aux"), tail("align_cosine"),
                    tail("removed_energy"), tail("probe_mse"), last("diag_residual_cka")});
  }
  return rows;
}

std::string batch_sentence(const json& doc) {
  const auto& b = at(doc, "batch_check");
  if (!b.is_object() || !b.contains("equal")) return "Identical batches across arms: not checked.\n";
  int64_t compared = 0;
  for (const auto& [seed, per_arm] : at(b, "seeds").items())
    for (const auto& [arm, c] : per_arm.items()) compared += c.value("steps_compared", int64_t{0});
  if (b["equal"].get<bool>())
    return "Identical batches across arms: verified (every arm's batch_chain, the hash of every step's batches from step 0, equals Baseline's at each of the " +
           std::to_string(compared) + " logged steps compared).\n";
  return "Identical batches across arms: NOT verified: some arm's batch_chain differs from Baseline's (report.json, batch_check); the comparison is not controlled.\n";
}

Chart curve(const json& doc, const char* key, const std::string& title, bool aux_arms_only) {
  Chart c;
  c.title = title;
  c.y_label = key;
  for (const auto& a : arms(doc)) {
    if (a.key == "base" || (aux_arms_only && a.key == "baseline")) continue;
    Series s;
    s.name = a.label;
    for (const auto& row : at(at(doc, "training"), a.key)) {
      const double y = number(row, key);
      if (std::isfinite(y)) s.points.push_back({number(row, "step"), y});
    }
    c.series.push_back(s);
  }
  return c;
}

std::string timing(const json& doc) {
  const auto& t = at(doc, "timing");
  return "Wall time: recording " + fmt::format("{:.0f}", number(t, "record_s", 0)) + " s, fine-tuning " +
         fmt::format("{:.0f}", number(t, "train_s", 0)) + " s, evaluation " +
         fmt::format("{:.0f}", number(t, "eval_s", 0)) + " s, diagnostics " +
         fmt::format("{:.0f}", number(t, "diagnose_s", 0)) + " s, total " +
         fmt::format("{:.0f}", number(t, "total_s", 0)) + " s (the sum of the stages, each timed when it last ran).\n";
}

std::string title(const json& doc) {
  if (at(doc, "protocol").value("command", "") == "demo")
    return "fibertune demo: fine-tuning the pretrained tiny pi0.5, Baseline vs FiberTune";
  return "fibertune compare: " + std::to_string(arms(doc).size() - 1) + " arms x " + std::to_string(seeds(doc)) +
         " seeds on the embedded pick-place";
}

std::string scope(const json& doc) {
  if (seeds(doc) == 1)
    return "One seed, one run per arm: a single controlled comparison at toy scale, not a multi-seed result"
           " (that is `fibertune compare --seeds 8`).";
  return std::to_string(seeds(doc)) +
         " seeds per arm at toy scale; rates pool every seed's paired trials, differences respect the seeds.";
}

// The report's sections as (heading, markdown body, tables) in order; the HTML page and the
// markdown render the same content.
struct Section {
  std::string heading, text;
  std::vector<std::pair<std::string, Rows>> tables;  // (sub-heading, rows)
};

std::vector<Section> sections(const json& doc) {
  std::vector<Section> out;
  out.push_back({"Protocol (fixed before any result)", protocol(doc), {}});
  out.push_back({"Does the setting have the problem FiberTune addresses?", premise(doc), {}});
  Section behaviour{"Behaviour (paper Table 2 layout)", "", {}};
  for (size_t s = 0; s < std::size(kStages); ++s) {
    behaviour.tables.push_back({kStageNames[s], behaviour_rows(doc, kStages[s])});
    if (!at(doc, "paired").empty())
      behaviour.tables.push_back(
          {std::string(kStageNames[s]) + ": paired differences", difference_rows(doc, kStages[s])});
  }
  if (seeds(doc) > 1)
    behaviour.tables.push_back({"task success per seed (in-distribution, held-out)", per_seed_rows(doc)});
  out.push_back(behaviour);
  out.push_back({"Representation diagnostics (paper Table 3 layout)", "", {{"", diagnostic_rows(doc)}}});
  out.push_back({"Training", batch_sentence(doc), {{"", training_rows(doc)}}});
  return out;
}

// Markdown lines ("- item" or a paragraph) as HTML.
std::string html_text(const std::string& markdown_lines) {
  std::string out = "<ul>\n";
  size_t start = 0;
  while (start < markdown_lines.size()) {
    const size_t end = markdown_lines.find('\n', start);
    const auto line = markdown_lines.substr(start, end - start);
    if (line.starts_with("- "))
      out += "<li>" + escape_xml(line.substr(2)) + "</li>\n";
    else if (!line.empty())
      out += "</ul><p>" + escape_xml(line) + "</p><ul>\n";
    if (end == std::string::npos) break;
    start = end + 1;
  }
  return out + "</ul>\n";
}

}  // namespace

std::string experiment_report_markdown(const json& doc) {
  std::string md = "# " + title(doc) + "\n\n" + scope(doc) + "\n\n";
  for (const auto& s : sections(doc)) {
    md += "## " + s.heading + "\n\n" + s.text + (s.text.empty() ? "" : "\n");
    for (const auto& [heading, rows] : s.tables)
      md += (heading.empty() ? "" : "### " + heading + "\n\n") + table(rows, false) + "\n";
  }
  md += "Charts of every training curve: report.html.\n\n" + timing(doc);
  return md;
}

std::string experiment_report_html(const json& doc) {
  std::string h = "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>" + escape_xml(title(doc)) +
                  "</title>\n<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
                  "table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;"
                  "font-size:13px}th{background:#f3f3f3}.charts{display:flex;flex-wrap:wrap;gap:12px}</style>"
                  "</head><body>\n";
  h += "<h1>" + escape_xml(title(doc)) + "</h1>\n<p>" + escape_xml(scope(doc)) + "</p>\n";
  for (const auto& s : sections(doc)) {
    h += "<h2>" + escape_xml(s.heading) + "</h2>\n" + (s.text.empty() ? "" : html_text(s.text));
    for (const auto& [heading, rows] : s.tables)
      h += (heading.empty() ? "" : "<h3>" + escape_xml(heading) + "</h3>\n") + table(rows, true);
  }
  h += "<div class=\"charts\">\n";
  h += svg_line_chart(curve(doc, "task_loss", "task loss", false));
  h += svg_line_chart(curve(doc, "val_task_loss", "validation task loss", false));
  h += svg_line_chart(curve(doc, "rho_aux", "rho_aux (aux pressure)", true));
  h += svg_line_chart(curve(doc, "align_cosine", "alignment cosine reached", true));
  h += svg_line_chart(curve(doc, "rank", "rank loss (-H_shape)", true));
  h += svg_line_chart(curve(doc, "removed_energy", "energy removed by the filter", true));
  h += svg_line_chart(curve(doc, "probe_mse", "action probe MSE", true));
  h += svg_line_chart(curve(doc, "diag_residual_cka", "residual CKA on the validation frames", false));
  h += svg_line_chart(
      curve(doc, "diag_residual_effective_rank", "residual effective rank on the validation frames", false));
  h += "</div>\n<p>" + escape_xml(timing(doc)) + "</p>\n</body></html>\n";
  return h;
}

std::string experiment_report_summary(const json& doc) {
  std::string out = scope(doc) + "\n";
  for (const auto& a : arms(doc))
    out += a.label + ": in-distribution success " + rate_cell(counts_of(doc, a.key, "in_distribution"), "success") +
           ", held-out green " + rate_cell(counts_of(doc, a.key, "held_out"), "success") + "\n";
  for (const auto& [key, paired] : at(doc, "paired").items())
    out += label_of(doc, key) + " - Baseline, success: in-distribution " +
           difference_cell(at(at(paired, "in_distribution"), "success")) + "; held-out " +
           difference_cell(at(at(paired, "held_out"), "success")) + "\n";
  out += batch_sentence(doc);
  return out;
}

}  // namespace fibertune::report
