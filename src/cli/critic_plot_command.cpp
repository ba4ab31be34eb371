// `pace critic plot`: the paper's Fig. 1 (target, C_raw and C_hat along an episode, phase
// boundaries marked) for any episode of any store the critic can read.
#include <cstdio>
#include <memory>
#include <string>

#include "cli/commands.h"
#include "core/error.h"
#include "critic/critic.h"
#include "critic/critic_metrics.h"
#include "data/episode_store.h"
#include "eval/plots.h"
#include "nn/torch_runtime.h"

namespace pace::cli {

void add_critic_plot_command(CLI::App& app) {
  CLI::App* critic = app.get_subcommand("critic");
  auto* cmd = critic->add_subcommand(
      "plot",
      "Draw a critic's remaining-cost estimate along one episode (the paper's Fig. 1): the eq (2) target, "
      "C_raw and C_hat per frame, dashed lines at the phase boundaries. Needs gnuplot.\n"
      "Example: pace critic plot --critic critic.pt --data demos.h5 --episode demo_3 --out fig.png");
  struct Args {
    std::string critic, data, episode, out, title;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--critic", a->critic, "critic checkpoint (.pt)")->required();
  cmd->add_option("--data", a->data, "episode store (.h5)")->required();
  cmd->add_option("--episode", a->episode, "episode name in the store, e.g. demo_3")->required();
  cmd->add_option("--out", a->out, "PNG to write, atomically")->required();
  cmd->add_option("--title", a->title, "picture title (default: store, episode, task and outcome)");
  cmd->callback([a] {
    // Everything that can be wrong with the input is found before the critic is loaded.
    EpisodeReader reader(a->data);
    const EpisodeInfo* info = nullptr;
    for (const auto& e : reader.episodes()) {
      if (e.name == a->episode) info = &e;
    }
    if (!info) {
      throw Error(
          "no such episode in the store (" + std::to_string(reader.episodes().size()) + " episodes, " +
              (reader.episodes().empty() ? std::string("none")
                                         : reader.episodes().front().name + " .. " + reader.episodes().back().name) +
              ")",
          {a->data, a->episode, "--episode"});
    }
    if (!plots::gnuplot_available()) throw Error("drawing needs gnuplot, which is not installed", {a->out, "", ""});
    set_torch_threads(1);
    const Critic critic = Critic::load(a->critic);
    const Episode episode = reader.read(a->episode, critic.read_options());
    critic.check_compatible(episode, a->data);
    const CriticEpisodeResult r = critic_episode_results(critic, {&episode}, a->data).at(0);
    const std::string title = !a->title.empty()
                                  ? a->title
                                  : a->data + ":" + a->episode + ", task " + std::to_string(info->task_id) + " " +
                                        info->task_name + ", " + (info->success ? "success" : "failure") + " (critic " +
                                        variant_name(critic.config().variant) + ")";
    plots::remaining_cost_plot(a->out, title, r.target, r.cost_raw, r.cost_hat, r.phase);
    std::printf("%s: %s:%s, %zu frames, task %lld %s, %s\n", a->out.c_str(), a->data.c_str(), a->episode.c_str(),
                r.target.size(), static_cast<long long>(info->task_id), info->task_name.c_str(),
                info->success ? "success" : "failure");
  });
}

}  // namespace pace::cli
