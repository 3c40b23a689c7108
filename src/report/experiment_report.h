// The report of the controlled fine-tuning experiment (`fibertune demo`, `fibertune compare`),
// from the JSON document it writes (report.json):
//
//   protocol        {command, base, teacher, seeds, seeding, arms[{key, label, variant, aux_scale,
//                    lambda_align, lambda_rank}], target{...}, training{...}, evaluation{...},
//                    diagnostics{...}}
//   arms            [{key, label}]: "base" first, then the fine-tuned arms, "baseline" among them
//   eval            {arm: eval::EvalReport::to_json() pooled over the seeds}
//   eval_per_seed   {arm: [{seed, in_distribution, held_out_pooled}]}
//   paired          {arm: {all|in_distribution|held_out: {contact|lift|success: {pairs, only_first,
//                    only_second, difference, newcombe95, bootstrap95, mcnemar_p, resolved}}}}
//                    (arm - Baseline, every arm but the base and Baseline)
//   paired_vs_base  {arm: the same, arm - Base}
//   diagnostics     {arm: [`fibertune diagnose --json` object per seed]} (the base: one)
//   training        {arm: metrics.jsonl rows averaged over the seeds at each step}
//   batch_check     {equal, seeds{seed_<s>{arm{steps_compared, mismatched, equal}}}}
//   timing          {record_s, train_s, eval_s, diagnose_s, total_s}
//
// The protocol comes first, then whether the setting has the problem the paper addresses
// (does task-only fine-tuning lower colour decodability, residual CKA / effective rank and green
// success relative to the base), then behaviour and diagnostics separately, each stated as
// measured. Torch-free: it reads JSON only.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace fibertune::report {

std::string experiment_report_markdown(const nlohmann::json& doc);
// One self-contained HTML page: the same sections, plus inline SVG charts of the training
// curves (task and validation loss, rho_aux, the aux terms, the filter's removed energy, the
// probe's MSE, the alignment cosine). No scripts, no external resources.
std::string experiment_report_html(const nlohmann::json& doc);
// The few lines printed at the end: the headline rates and differences.
std::string experiment_report_summary(const nlohmann::json& doc);

}  // namespace fibertune::report
