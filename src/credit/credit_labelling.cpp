// Labelling a store with a critic: see credit_labelling.h.
#include "credit/credit_labelling.h"

#include "core/error.h"
#include "credit/phase_progress_credit.h"
#include "data/episode_store.h"

namespace pace {

EpisodeLabelling label_episode(const Critic& critic, const Episode& e, const std::string& data_path,
                               const CreditConfig& config) {
  const RemainingCostModel& costs = critic.cost_model();
  CriticPrediction p = critic.predict({&e}, data_path).at(0);
  std::vector<double> target = costs.targets(e.info);
  // eq (10) in return units, with the critic's gamma and this task's C_fail.
  std::vector<double> credit =
      episode_credit(p.cost_hat, e.info.success, costs.c_fail(e.info.task_id), costs.gamma(), config);
  EpisodeLabelling out;
  EpisodeLabels& l = out.labels;
  l.floats["cost_target"] = std::vector<float>(target.begin(), target.end());
  l.floats["cost_raw"] = std::vector<float>(p.cost_raw.begin(), p.cost_raw.end());
  l.floats["cost_hat"] = std::vector<float>(p.cost_hat.begin(), p.cost_hat.end());
  l.floats["progress_pred"] = p.progress_pred;
  l.floats["credit"] = std::vector<float>(credit.begin(), credit.end());
  l.ints["phase_pred"] = p.phase_pred;
  out.credit = {e.info.name, e.info, std::move(credit)};
  return out;
}

CreditLabelling assemble_labelling(std::vector<EpisodeLabelling> episodes, const Critic& critic,
                                   const std::string& critic_path, const std::string& data_path,
                                   const CreditConfig& config) {
  const RemainingCostModel& costs = critic.cost_model();
  CreditLabelling out;
  LabelsFile& labels = out.labels;
  // [credit] source = "phase_progress" on a critic with both heads: eq (10) on the cost its
  // predicted phase and progress imply (phase_progress_credit.h), which needs every episode's
  // length for L_task; other critics keep the C_hat credit of label_episode.
  const bool phase_progress = config.source == CreditSource::kPhaseProgress && critic.config().uses_phase() &&
                              critic.config().uses_progress();
  if (phase_progress) {
    std::vector<EpisodeInfo> infos;
    for (const EpisodeLabelling& e : episodes) infos.push_back(e.credit.info);
    const std::map<int64_t, double> typical = typical_success_lengths(infos);
    std::map<int64_t, int64_t> phases;
    for (const CriticTask& task : critic.tasks()) phases[task.task_id] = task.num_phases;
    for (EpisodeLabelling& e : episodes) {
      const EpisodeInfo& info = e.credit.info;
      const std::vector<double> cost =
          potential_cost(e.labels.ints.at("phase_pred"), e.labels.floats.at("progress_pred"), phases.at(info.task_id),
                         typical.at(info.task_id), info.name, "progress_pred");
      e.credit.credit = episode_credit(cost, info.success, costs.c_fail(info.task_id), costs.gamma(), config);
      e.labels.floats["cost_phase_progress"] = std::vector<float>(cost.begin(), cost.end());
      e.labels.floats["credit"] = std::vector<float>(e.credit.credit.begin(), e.credit.credit.end());
    }
  }
  std::vector<EpisodeCredit> credits;
  credits.reserve(episodes.size());
  for (EpisodeLabelling& e : episodes) {
    labels.episodes[e.credit.name] = std::move(e.labels);
    credits.push_back(std::move(e.credit));
  }
  out.conditions = assign_conditions(credits, config);
  for (auto& [name, l] : labels.episodes) l.ints["condition"] = out.conditions.condition.at(name);
  labels.number_attrs["gamma"] = costs.gamma();
  labels.number_attrs["horizon"] = config.horizon;
  labels.number_attrs["q_pos"] = config.q_pos;
  labels.number_attrs["q_neg"] = config.q_neg;
  labels.number_attrs["rho_fail"] = config.rho_fail;
  labels.string_attrs["failure_end"] = failure_end_name(config.failure_end);
  labels.string_attrs["thresholds"] = out.conditions.thresholds_json();
  labels.string_attrs["cost_model"] = costs.to_json();
  labels.string_attrs["critic"] = critic_path;
  labels.string_attrs["critic_variant"] = variant_name(critic.config().variant);
  labels.string_attrs["credit_source"] = credit_source_name(phase_progress ? CreditSource::kPhaseProgress : CreditSource::kCost);
  labels.string_attrs["source_data"] = data_path;
  return out;
}

void replace_credit(CreditLabelling& labelling, std::vector<EpisodeCredit> credits, const CreditConfig& config,
                    const std::string& credit_source, const std::string& data_path) {
  for (const EpisodeCredit& c : credits) {
    auto it = labelling.labels.episodes.find(c.name);
    if (it == labelling.labels.episodes.end()) throw Error("the labelling has no such episode", {data_path, c.name, ""});
    it->second.floats["credit"] = std::vector<float>(c.credit.begin(), c.credit.end());
  }
  labelling.conditions = assign_conditions(credits, config);
  for (auto& [name, l] : labelling.labels.episodes) l.ints["condition"] = labelling.conditions.condition.at(name);
  labelling.labels.string_attrs["thresholds"] = labelling.conditions.thresholds_json();
  labelling.labels.string_attrs["credit_source"] = credit_source;
}

CreditLabelling label_episodes(const Critic& critic, const std::string& critic_path, const std::string& data_path,
                               const CreditConfig& config) {
  validate_credit_config(config);
  EpisodeReader reader(data_path);
  critic.check_compatible(reader);
  std::vector<EpisodeLabelling> episodes;
  for (const auto& info : reader.episodes()) {
    Episode e = reader.read(info.name, critic.read_options());
    episodes.push_back(label_episode(critic, e, data_path, config));
  }
  return assemble_labelling(std::move(episodes), critic, critic_path, data_path, config);
}

}  // namespace pace
