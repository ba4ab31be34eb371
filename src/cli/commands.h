#pragma once
// Each verb group of `pace` registers its subcommands here; main.cpp calls them in order.
// A handler throws pace::Error for bad input; main turns it into one line and exit code 1.
#include <CLI/CLI.hpp>

namespace pace::cli {

void add_data_commands(CLI::App& app);
void add_annotate_command(CLI::App& app);  // after add_data_commands: adds `data annotate`
void add_sim_commands(CLI::App& app);
void add_critic_commands(CLI::App& app);
void add_policy_commands(CLI::App& app);
void add_policy_eval_command(CLI::App& app);  // after add_policy_commands: adds `policy eval`
void add_credit_eval_command(CLI::App& app);  // after add_critic_commands: adds `credit eval`
void add_credit_export_command(CLI::App& app);  // after add_critic_commands: adds `credit export`
void add_features_commands(CLI::App& app);    // after add_data_commands: adds `data features`, `encoder`
void add_critic_plot_command(CLI::App& app);  // after add_critic_commands: adds `critic plot`
void add_stats_commands(CLI::App& app);
void add_loop_commands(CLI::App& app);
void add_study_command(CLI::App& app);   // `pace study`: many seeds, development states, exact tests
void add_launch_command(CLI::App& app);  // `pace launch --nproc N -- <command>`

}  // namespace pace::cli
