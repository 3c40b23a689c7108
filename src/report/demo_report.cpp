#include "report/demo_report.h"

#include <cmath>
#include <cstdio>
#include <vector>

#include "report/svg_chart.h"

namespace fibertune::report {
namespace {

using nlohmann::json;

const char* const kArmKeys[] = {"base", "baseline", "fibertune"};
const char* const kArmNames[] = {"Base", "Baseline", "FiberTune"};
const char* const kStages[] = {"contact", "lift", "success"};
const char* const kStageNames[] = {"contact", "lift", "task success"};

std::string fmt(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

double number(const json& j, const char* key, double fallback = std::nan("")) {
  return j.is_object() && j.contains(key) && j[key].is_number() ? j[key].get<double>() : fallback;
}

// "k/n (p%) [lo, hi]" from a counts_json stage entry.
std::string rate_cell(const json& counts, const char* stage) {
  if (!counts.is_object() || !counts.contains(stage)) return "-";
  const auto& s = counts[stage];
  const auto n = counts.value("trials", 0);
  return std::to_string(s.value("count", 0)) + "/" + std::to_string(n) + " (" + fmt("%.1f", 100 * s.value("rate", 0.0)) +
         "%) [" + fmt("%.1f", 100 * s["wilson95"][0].get<double>()) + ", " +
         fmt("%.1f", 100 * s["wilson95"][1].get<double>()) + "]";
}

std::string difference_cell(const json& paired, const char* split, const char* stage) {
  if (!paired.contains(split) || !paired[split].contains(stage) || !paired[split][stage].contains("difference"))
    return "-";
  const auto& d = paired[split][stage];
  std::string s = fmt("%+.1f", 100 * d["difference"].get<double>()) + " pp [" +
                  fmt("%+.1f", 100 * d["newcombe95"][0].get<double>()) + ", " +
                  fmt("%+.1f", 100 * d["newcombe95"][1].get<double>()) + "], p = " + fmt("%.2g", d["mcnemar_p"].get<double>());
  if (!d.value("resolved", false))
    s += ", no difference resolved";
  else if (d["mcnemar_p"].get<double>() >= 0.05)
    s += ", borderline: the exact test does not reject";
  return s;
}

const json& counts_of(const json& doc, const char* arm, const std::string& row) {
  static const json none;
  const auto& e = doc["eval"][arm];
  if (row == "in_distribution" || row == "all") return e.contains(row) ? e[row] : none;
  if (row == "held_out") return e.contains("held_out_pooled") ? e["held_out_pooled"] : none;
  return e.contains("per_condition") && e["per_condition"].contains(row) ? e["per_condition"][row] : none;
}

// A markdown or HTML table from rows of cells (the first row is the header).
std::string table(const std::vector<std::vector<std::string>>& rows, bool html) {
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

std::vector<std::vector<std::string>> behaviour_rows(const json& doc, const char* stage) {
  std::vector<std::vector<std::string>> rows = {{"condition", "Base", "Baseline", "FiberTune", "FiberTune - Baseline"}};
  std::vector<std::pair<std::string, std::string>> lines;  // (row key, label)
  for (const auto& c : doc["protocol"]["evaluation"]["colors"]) {
    const auto name = c.get<std::string>();
    const bool held = name == "green";
    lines.push_back({name, name + (held ? " (held out)" : "")});
  }
  lines.push_back({"in_distribution", "in-distribution, pooled"});
  lines.push_back({"held_out", "held-out, pooled"});
  for (const auto& [key, label] : lines) {
    std::vector<std::string> row = {label};
    for (const char* arm : kArmKeys) row.push_back(rate_cell(counts_of(doc, arm, key), stage));
    const bool pooled = key == "in_distribution" || key == "held_out";
    row.push_back(pooled ? difference_cell(doc["paired"], key.c_str(), stage) : "");
    rows.push_back(row);
  }
  return rows;
}

const json& diag(const json& doc, const char* arm) { return doc["diagnostics"][arm]; }

std::vector<std::vector<std::string>> diagnostic_rows(const json& doc) {
  std::vector<std::vector<std::string>> rows = {{"diagnostic", "Base", "Baseline", "FiberTune"}};
  const std::pair<const char*, const char*> keys[] = {
      {"probe_r2", "action probe R^2 (cross-fit)"},
      {"residual_cka", "residual CKA with the teacher"},
      {"residual_effective_rank", "residual effective rank"},
      {"full_token_cka", "full-token CKA with the teacher"},
      {"full_token_effective_rank", "full-token effective rank"},
      {"h_shape", "H_shape"}};
  for (const auto& [key, label] : keys) {
    std::vector<std::string> row = {label};
    for (const char* arm : kArmKeys) {
      const double v = number(diag(doc, arm), key);
      row.push_back(std::isfinite(v) ? fmt("%.4g", v) : "-");
    }
    rows.push_back(row);
  }
  std::vector<std::string> row = {"colour decodability (linear probe, all hues)"};
  for (const char* arm : kArmKeys) {
    const auto& d = diag(doc, arm);
    row.push_back(d.contains("color_decodability") ? fmt("%.3f", number(d["color_decodability"], "tokens")) : "-");
  }
  rows.push_back(row);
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
  std::string out;
  const auto& base = diag(doc, "base");
  const auto& tuned = diag(doc, "baseline");
  const auto compare = [&](const std::string& what, double b, double t, const char* format) {
    if (!std::isfinite(b) || !std::isfinite(t)) return what + ": not measured.\n";
    if (fmt(format, b) == fmt(format, t))
      return "- Task-only fine-tuning left " + what + " unchanged at " + fmt(format, b) + ".\n";
    return "- Task-only fine-tuning " + std::string(t < b ? "lowered" : "raised") + " " + what + " from " +
           fmt(format, b) + " (base) to " + fmt(format, t) + " (Baseline).\n";
  };
  const auto decod = [](const json& d) {
    return d.contains("color_decodability") ? number(d["color_decodability"], "tokens") : std::nan("");
  };
  const double chance = base.contains("color_decodability") ? number(base["color_decodability"], "chance") : std::nan("");
  out += compare("the colour decodability of the hooked tokens" +
                     (std::isfinite(chance) ? " (chance " + fmt("%.3f", chance) + ")" : std::string()),
                 decod(base), decod(tuned), "%.3f");
  out += compare("the residual CKA with the teacher", number(base, "residual_cka"), number(tuned, "residual_cka"), "%.4f");
  out += compare("the residual effective rank", number(base, "residual_effective_rank"),
                 number(tuned, "residual_effective_rank"), "%.3f");
  const auto green = [&](const char* arm) { return counts_of(doc, arm, "held_out"); };
  out += "- Held-out green success: base " + rate_cell(green("base"), "success") + ", Baseline " +
         rate_cell(green("baseline"), "success") + ".\n";
  out += "\nOne seed and these trial counts: a change smaller than its interval is not a finding.\n";
  return out;
}

std::string protocol(const json& doc) {
  const auto& p = doc["protocol"];
  const auto& t = p["target"];
  const auto& tr = p["training"];
  const auto& e = p["evaluation"];
  const auto& d = p["diagnostics"];
  std::string out;
  out += "- Base policy: `" + p.value("base", "") + "` (pi05-mini pretrained on every block colour in the standard layout; assets/README.md).\n";
  out += "- Teacher: `" + p.value("teacher", "") + "` (radio-tiny pretrained on labelled renders of the scene, frozen).\n";
  out += "- Target task: " + std::to_string(t.value("episodes", 0)) + " scripted demonstrations, " +
         t.value("layout", "") + " layout (never in the base's data), colours " + t["colors"].dump() +
         ", 0 or 1 distractor, DART noise " + fmt("%.1f", t.value("action_noise_deg", 0.0)) + " deg, seed " +
         std::to_string(t.value("seed", 0)) + ".\n";
  out += "- Fine-tuning: both arms start from the base and see the same batches in the same order (data seed " +
         std::to_string(tr.value("data_seed", 0)) + ") with the same flow noise (seed " + std::to_string(tr.value("seed", 0)) +
         "): " + std::to_string(tr.value("steps", 0)) + " steps of " + std::to_string(tr.value("batch_size", 0)) +
         " samples, learning rate " + fmt("%.3g", tr.value("peak_lr", 0.0)) + " -> " + fmt("%.3g", tr.value("decay_lr", 0.0)) +
         " (cosine, " + std::to_string(tr.value("warmup_steps", 0)) + " warm-up steps). FiberTune adds lambda_align " +
         fmt("%.4g", tr.value("lambda_align", 0.0)) + " and lambda_rank " + fmt("%.4g", tr.value("lambda_rank", 0.0)) +
         " after a " + std::to_string(tr.value("aux_warmup_steps", 0)) + "-step aux warm-up.\n";
  out += "- Evaluation: " + std::to_string(e.value("trials_per_color", 0)) + " paired trials per colour (every policy meets the same initial states), " +
         e.value("layout", "") + " layout, " + std::to_string(e.value("distractors", 0)) +
         " distractor(s), chunks replanned every " + std::to_string(e.value("replan_steps", 0)) +
         " steps; green held out. Rates with Wilson 95% intervals; FiberTune - Baseline over the paired trials with Newcombe's interval and McNemar's exact p (\"no difference resolved\" when the interval covers 0, \"borderline\" when it does not but p >= 0.05).\n";
  out += "- Diagnostics: " + std::to_string(d.value("frames", 0)) + " frames evenly spaced over " +
         std::to_string(d.value("episodes_per_color", 0)) +
         " demonstrations of each of the eight colours (green included), cross-fit action probe, the teacher's tokens of the same image; the policy reads a prompt without a colour word; colour decodability is a cross-fit linear probe for the block colour from each channel's maximum over the tokens.\n";
  return out;
}

std::string training_summary(const json& doc, bool html) {
  std::vector<std::vector<std::string>> rows = {
      {"arm", "final task loss", "validation loss", "rho_aux (last fifth)", "align (last fifth)", "rank (last fifth)"}};
  for (const char* v : {"baseline", "fibertune"}) {
    const auto& r = doc["training"][v];
    const auto last = [&](const char* key) {
      if (!r.is_array()) return std::string("-");
      for (auto it = r.rbegin(); it != r.rend(); ++it) {
        const double x = number(*it, key);
        if (std::isfinite(x)) return fmt("%.4g", x);
      }
      return std::string("-");
    };
    const auto tail = [&](const char* key) {
      const double x = tail_mean(r, key);
      return std::isfinite(x) ? fmt("%.4g", x) : std::string("-");
    };
    rows.push_back({std::string(v) == "baseline" ? "Baseline" : "FiberTune", last("task_loss"), last("val_task_loss"),
                    tail("rho_aux"), tail("align"), tail("rank")});
  }
  return table(rows, html);
}

Chart curve(const json& doc, const char* key, const std::string& title, const std::vector<const char*>& arms) {
  Chart c;
  c.title = title;
  c.y_label = key;
  for (const char* v : arms) {
    Series s;
    s.name = std::string(v) == "baseline" ? "Baseline" : "FiberTune";
    for (const auto& row : doc["training"][v]) {
      const double y = number(row, key);
      if (std::isfinite(y)) s.points.push_back({number(row, "step"), y});
    }
    c.series.push_back(s);
  }
  return c;
}

std::string timing(const json& doc) {
  const auto& t = doc["timing"];
  return "Wall time: recording " + fmt("%.0f", number(t, "record_s", 0)) + " s, fine-tuning " +
         fmt("%.0f", number(t, "train_s", 0)) + " s, evaluation " + fmt("%.0f", number(t, "eval_s", 0)) +
         " s, diagnostics " + fmt("%.0f", number(t, "diagnose_s", 0)) + " s, total " +
         fmt("%.0f", number(t, "total_s", 0)) + " s (stages reused from an earlier run count 0).\n";
}

const char* const kTitle = "fibertune demo: fine-tuning the pretrained tiny pi0.5, Baseline vs FiberTune";
const char* const kScope =
    "One seed, one run per arm: a single controlled comparison at toy scale, not a multi-seed result.";

}  // namespace

std::string demo_report_markdown(const json& doc) {
  std::string md = "# " + std::string(kTitle) + "\n\n" + kScope + "\n\n## Protocol (fixed before any result)\n\n";
  md += protocol(doc);
  md += "\n## Does the setting have the problem FiberTune addresses?\n\n" + premise(doc);
  md += "\n## Behaviour (paper Table 2 layout)\n\n";
  for (size_t s = 0; s < std::size(kStages); ++s)
    md += "### " + std::string(kStageNames[s]) + "\n\n" + table(behaviour_rows(doc, kStages[s]), false) + "\n";
  md += "## Representation diagnostics (paper Table 3 layout)\n\n" + table(diagnostic_rows(doc), false) + "\n";
  md += "## Training\n\n" + training_summary(doc, false) + "\nCharts of every curve: report.html.\n\n" + timing(doc);
  return md;
}

std::string demo_report_html(const json& doc) {
  std::string h = "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>" + escape_xml(kTitle) +
                  "</title>\n<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
                  "table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;"
                  "font-size:13px}th{background:#f3f3f3}.charts{display:flex;flex-wrap:wrap;gap:12px}</style>"
                  "</head><body>\n";
  const auto para = [](const std::string& markdown_lines) {
    std::string out = "<ul>\n";
    size_t start = 0;
    while (start < markdown_lines.size()) {
      const size_t end = markdown_lines.find('\n', start);
      const auto line = markdown_lines.substr(start, end - start);
      if (line.rfind("- ", 0) == 0) out += "<li>" + escape_xml(line.substr(2)) + "</li>\n";
      else if (!line.empty()) out += "</ul><p>" + escape_xml(line) + "</p><ul>\n";
      if (end == std::string::npos) break;
      start = end + 1;
    }
    return out + "</ul>\n";
  };
  h += "<h1>" + escape_xml(kTitle) + "</h1>\n<p>" + escape_xml(kScope) + "</p>\n";
  h += "<h2>Protocol (fixed before any result)</h2>\n" + para(protocol(doc));
  h += "<h2>Does the setting have the problem FiberTune addresses?</h2>\n" + para(premise(doc));
  h += "<h2>Behaviour (paper Table 2 layout)</h2>\n";
  for (size_t s = 0; s < std::size(kStages); ++s)
    h += "<h3>" + std::string(kStageNames[s]) + "</h3>\n" + table(behaviour_rows(doc, kStages[s]), true);
  h += "<h2>Representation diagnostics (paper Table 3 layout)</h2>\n" + table(diagnostic_rows(doc), true);
  h += "<h2>Training</h2>\n" + training_summary(doc, true) + "<div class=\"charts\">\n";
  h += svg_line_chart(curve(doc, "task_loss", "task loss", {"baseline", "fibertune"}));
  h += svg_line_chart(curve(doc, "val_task_loss", "validation task loss", {"baseline", "fibertune"}));
  h += svg_line_chart(curve(doc, "rho_aux", "rho_aux (aux pressure)", {"fibertune"}));
  h += svg_line_chart(curve(doc, "align", "alignment loss", {"fibertune"}));
  h += svg_line_chart(curve(doc, "rank", "rank loss", {"fibertune"}));
  h += "</div>\n<p>" + escape_xml(timing(doc)) + "</p>\n</body></html>\n";
  return h;
}

std::string demo_report_summary(const json& doc) {
  std::string out = std::string(kScope) + "\n";
  for (size_t a = 0; a < std::size(kArmKeys); ++a)
    out += std::string(kArmNames[a]) + ": in-distribution success " +
           rate_cell(counts_of(doc, kArmKeys[a], "in_distribution"), "success") + ", held-out green " +
           rate_cell(counts_of(doc, kArmKeys[a], "held_out"), "success") + "\n";
  out += "FiberTune - Baseline, success: in-distribution " + difference_cell(doc["paired"], "in_distribution", "success") +
         "; held-out " + difference_cell(doc["paired"], "held_out", "success") + "\n";
  return out;
}

}  // namespace fibertune::report
