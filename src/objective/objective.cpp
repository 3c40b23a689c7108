#include "objective/objective.h"

#include <cmath>

#include "core/error.h"
#include "objective/alignment.h"
#include "objective/spectral_entropy.h"
#include "objective/token_pairing.h"

namespace fibertune {

AuxLosses aux_losses(const torch::Tensor& tokens, const torch::Tensor& prepared_teacher, const RidgeFilter* filter,
                     FixedAdapterImpl* adapter, const VariantSpec& spec) {
  check(tokens.dim() == 3, "tokens: expected [B, T, d], got ", tokens.sizes());
  AuxLosses out;
  if (!spec.any()) return out;
  check(!spec.filter || filter != nullptr, "aux losses: the variant filters but no filter was given");
  out.residual = spec.filter ? filter->residual(tokens) : tokens;
  if (spec.align) {
    check(adapter != nullptr && prepared_teacher.defined(),
          "aux losses: alignment needs the adapter and teacher tokens");
    out.align = alignment_loss(adapter->forward(out.residual), prepared_teacher);
  }
  if (spec.rank) out.rank = -spectral_entropy(out.residual.reshape({-1, tokens.size(2)}));
  return out;
}

Objective::Objective(const ObjectiveOptions& options, int64_t token_dim, int64_t teacher_dim, int64_t action_dim,
                     torch::Device device)
    : options_(options),
      spec_(variant_spec(options.variant)),
      token_dim_(token_dim),
      teacher_dim_(teacher_dim),
      action_dim_(action_dim) {
  options_.schedule.validate();
  if (spec_.align) {
    adapter_ = FixedAdapter(
        FixedAdapterOptions(token_dim, teacher_dim).hidden(options.adapter_hidden).seed(options.adapter_seed));
    adapter_->to(device);
    adapter_->eval();
  }
  if (spec_.filter) probe_.emplace(token_dim, action_dim, options.probe, device);
}

AuxTerms Objective::compute(const torch::Tensor& tokens_in, const torch::Tensor& teacher,
                            const torch::Tensor& probe_target, int64_t step) {
  AuxTerms terms;
  if (!spec_.any()) return terms;  // baseline: nothing enters the graph
  check(tokens_in.dim() == 3 && tokens_in.size(2) == token_dim_, "hooked tokens: expected [B, T, ", token_dim_,
        "], got ", tokens_in.sizes());
  // The auxiliary terms run in float32 even when the policy computes in bfloat16.
  const auto tokens = tokens_in.is_floating_point() && c10::elementSize(tokens_in.scalar_type()) < 4
                          ? tokens_in.to(torch::kFloat)
                          : tokens_in;
  std::optional<RidgeFilter> filter;
  if (spec_.filter) {
    check(probe_target.dim() == 2 && probe_target.size(0) == tokens.size(0) && probe_target.size(1) == action_dim_,
          "probe target: expected [", tokens.size(0), ", ", action_dim_, "], got ", probe_target.sizes());
    probe_->update(tokens.detach().mean(1), probe_target);
    terms.probe_mse = probe_->last_mse();
    filter.emplace(probe_->weight().to(tokens.scalar_type()), options_.eta);
  }
  torch::Tensor prepared;
  if (spec_.align) {
    check(teacher.dim() == 3 && teacher.size(0) == tokens.size(0) && teacher.size(2) == teacher_dim_,
          "teacher tokens: expected [", tokens.size(0), ", T_t, ", teacher_dim_, "], got ", teacher.sizes());
    prepared = prepare_teacher(pair_teacher_tokens(teacher.to(tokens.scalar_type()), tokens.size(1)));
  }
  terms.losses = aux_losses(tokens, prepared, filter ? &*filter : nullptr, adapter_ ? adapter_.get() : nullptr, spec_);
  terms.lambda_align = spec_.align ? options_.schedule.align_at(step) : 0.0;
  terms.lambda_rank = spec_.rank ? options_.schedule.rank_at(step) : 0.0;
  terms.weighted = torch::zeros({}, tokens.options());
  if (spec_.align) terms.weighted = terms.weighted + terms.lambda_align * terms.losses.align;
  if (spec_.rank) {
    terms.weighted = terms.weighted + terms.lambda_rank * terms.losses.rank;
    terms.h_shape = -terms.losses.rank.detach();
  }
  if (spec_.filter) {
    torch::NoGradGuard no_grad;
    terms.removed_energy = filter->projection(tokens).pow(2).sum() / tokens.pow(2).sum().clamp_min(1e-30);
  }
  return terms;
}

torch::Tensor Objective::pressure(const AuxTerms& terms, const torch::Tensor& task_loss) {
  const auto task = task_loss.detach().to(torch::kDouble);
  auto aux = torch::zeros({}, task.options());
  if (terms.losses.align.defined()) aux = aux + terms.lambda_align * terms.losses.align.detach().abs();
  if (terms.losses.rank.defined()) aux = aux + terms.lambda_rank * terms.losses.rank.detach().abs();
  return torch::where(task > 0, aux / task, torch::zeros_like(aux));
}

std::map<std::string, torch::Tensor> Objective::state() const {
  std::map<std::string, torch::Tensor> out;
  if (probe_) out = probe_->state();
  if (adapter_) {
    for (const auto& item : adapter_->named_parameters()) out["adapter." + item.key()] = item.value().detach().cpu();
  }
  return out;
}

void Objective::load_state(const std::map<std::string, torch::Tensor>& state) {
  if (probe_) probe_->load_state(state);
  if (adapter_) {
    torch::NoGradGuard no_grad;
    for (auto& item : adapter_->named_parameters()) {
      const auto it = state.find("adapter." + item.key());
      check(it != state.end(), "objective checkpoint: missing tensor 'adapter.", item.key(), "'");
      check(it->second.sizes() == item.value().sizes(), "objective checkpoint: tensor 'adapter.", item.key(),
            "' has shape ", it->second.sizes(), ", expected ", item.value().sizes());
      item.value().copy_(it->second);
    }
  }
}

}  // namespace fibertune
