// The report of `fibertune demo`, from the JSON document the demo writes (report.json):
//
//   protocol     {base, teacher, target{...}, training{...}, evaluation{...}, diagnostics{...}}
//   arms         ["Base", "Baseline", "FiberTune"]
//   eval         {base|baseline|fibertune: eval::EvalReport::to_json()}
//   paired       {all|in_distribution|held_out: {contact|lift|success: {pairs, only_first,
//                 only_second, difference, newcombe95, mcnemar_p, resolved}}}  (FiberTune - Baseline)
//   diagnostics  {base|baseline|fibertune: `fibertune diagnose --json` objects}
//   training     {baseline|fibertune: metrics.jsonl rows}
//   timing       {record_s, train_s, eval_s, diagnose_s, total_s}
//
// The protocol comes first, then whether the setting has the problem the paper addresses
// (does task-only fine-tuning lower colour decodability, residual CKA / effective rank and green
// success relative to the base), then behaviour and diagnostics separately, each stated as
// measured. Torch-free: it reads JSON only.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace fibertune::report {

std::string demo_report_markdown(const nlohmann::json& doc);
// One self-contained HTML page: the same sections, plus inline SVG charts of the training
// curves (task loss, validation loss, aux terms, rho_aux). No scripts, no external resources.
std::string demo_report_html(const nlohmann::json& doc);
// The few lines the demo prints at the end: the headline rates and where the report is.
std::string demo_report_summary(const nlohmann::json& doc);

}  // namespace fibertune::report
