// `pace stats ...`: the exact tests of the evaluation for a user's own numbers.
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "core/error.h"
#include "core/json_number.h"
#include "eval/statistics.h"

namespace pace::cli {

namespace {

std::vector<std::string> split_commas(const std::string& text, const std::string& option) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (true) {
    const size_t comma = text.find(',', start);
    std::string part = text.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    const size_t first = part.find_first_not_of(" \t");
    const size_t last = part.find_last_not_of(" \t");
    part = first == std::string::npos ? "" : part.substr(first, last - first + 1);
    if (part.empty()) {
      throw Error("empty value at position " + std::to_string(parts.size() + 1) + " in '" + text + "'",
                  {"", "", option});
    }
    parts.push_back(part);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return parts;
}

std::vector<double> parse_numbers(const std::string& text, const std::string& option) {
  std::vector<double> values;
  for (const std::string& part : split_commas(text, option)) {
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(part.c_str(), &end);
    if (end == part.c_str() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
      throw Error("'" + part + "' at position " + std::to_string(values.size() + 1) + " is not a finite number",
                  {"", "", option});
    }
    values.push_back(v);
  }
  return values;
}

std::vector<int64_t> parse_counts(const std::string& text, const std::string& option) {
  std::vector<int64_t> values;
  for (const std::string& part : split_commas(text, option)) {
    char* end = nullptr;
    errno = 0;
    const long long v = std::strtoll(part.c_str(), &end, 10);
    if (end == part.c_str() || *end != '\0' || errno == ERANGE) {
      throw Error("'" + part + "' at position " + std::to_string(values.size() + 1) + " is not an integer count",
                  {"", "", option});
    }
    if (v < 0) {
      throw Error("count " + part + " at position " + std::to_string(values.size() + 1) + " is negative",
                  {"", "", option});
    }
    values.push_back(v);
  }
  return values;
}

std::string text_number(double v) {
  if (std::isnan(v)) return "undefined";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, "%.6g", v);
  return buffer;
}

struct PairedOptions {
  std::string a, b;
  bool json = false;
};

std::shared_ptr<PairedOptions> add_paired_options(CLI::App* cmd) {
  auto options = std::make_shared<PairedOptions>();
  cmd->add_option("--a", options->a, "first method's values, comma-separated")->required();
  cmd->add_option("--b", options->b, "second method's values, paired with --a")->required();
  cmd->add_flag("--json", options->json, "print JSON instead of text");
  return options;
}

void add_wilcoxon(CLI::App& stats) {
  auto* cmd = stats.add_subcommand(
      "wilcoxon",
      "Paired two-sided Wilcoxon signed-rank test, exact p (zero differences dropped, midranks for ties).\n"
      "Example: pace stats wilcoxon --a 80,75,90,60 --b 70,75,85,40 --json");
  auto options = add_paired_options(cmd);
  cmd->callback([options] {
    const WilcoxonResult r = wilcoxon_signed_rank(parse_numbers(options->a, "--a"), parse_numbers(options->b, "--b"));
    if (options->json) {
      std::cout << nlohmann::json{{"W", r.w}, {"p", r.p}, {"n", r.n}}.dump() << "\n";
    } else {
      std::printf("Wilcoxon signed-rank (exact, two-sided): W = %s (W+ = %s, W- = %s), n = %lld nonzero, p = %s\n",
                  text_number(r.w).c_str(), text_number(r.w_plus).c_str(), text_number(r.w_minus).c_str(),
                  static_cast<long long>(r.n), text_number(r.p).c_str());
    }
  });
}

void add_signflip(CLI::App& stats) {
  auto* cmd = stats.add_subcommand(
      "signflip",
      "Exact two-sided sign-flip test over paired blocks (mean difference, all 2^n sign flips).\n"
      "Example: pace stats signflip --a 0.9,0.8,0.85 --b 0.7,0.75,0.6 --json");
  auto options = add_paired_options(cmd);
  cmd->callback([options] {
    const SignFlipResult r = sign_flip_test(parse_numbers(options->a, "--a"), parse_numbers(options->b, "--b"));
    if (options->json) {
      std::cout << nlohmann::json{{"p", r.p}}.dump() << "\n";
    } else {
      std::printf("sign-flip (exact, two-sided): mean difference = %s, n = %lld blocks, p = %s\n",
                  text_number(r.statistic).c_str(), static_cast<long long>(r.n), text_number(r.p).c_str());
    }
  });
}

void add_fisher(CLI::App& stats) {
  auto* cmd = stats.add_subcommand(
      "fisher",
      "Two-sided Fisher exact test on a 2x2 table: successes and failures of the first method, then of the "
      "second.\nExample: pace stats fisher --table 120,30,95,55 --json");
  auto table = std::make_shared<std::string>();
  auto json = std::make_shared<bool>(false);
  cmd->add_option("--table", *table, "A,B,C,D: first method's successes, failures, second's successes, failures")
      ->required();
  cmd->add_flag("--json", *json, "print JSON instead of text");
  cmd->callback([table, json] {
    const std::vector<int64_t> cells = parse_counts(*table, "--table");
    if (cells.size() != 4) {
      throw Error("needs exactly 4 counts A,B,C,D, got " + std::to_string(cells.size()), {"", "", "--table"});
    }
    const FisherResult r = fisher_exact(cells[0], cells[1], cells[2], cells[3]);
    if (*json) {
      std::cout << nlohmann::json{{"p", r.p}, {"odds_ratio", json_number(r.odds_ratio)}}.dump() << "\n";
    } else {
      std::printf("Fisher exact (two-sided): p = %s, sample odds ratio = %s\n", text_number(r.p).c_str(),
                  text_number(r.odds_ratio).c_str());
    }
  });
}

void add_holm(CLI::App& stats) {
  auto* cmd = stats.add_subcommand("holm",
                                   "Holm step-down correction of several p-values (monotone, capped at 1).\n"
                                   "Example: pace stats holm --p 0.0039,0.0039,0.02,0.3 --json");
  auto p = std::make_shared<std::string>();
  auto json = std::make_shared<bool>(false);
  cmd->add_option("--p", *p, "p-values in [0, 1], comma-separated")->required();
  cmd->add_flag("--json", *json, "print JSON instead of text");
  cmd->callback([p, json] {
    const std::vector<double> values = parse_numbers(*p, "--p");
    const std::vector<double> adjusted = holm_adjust(values);
    if (*json) {
      std::cout << nlohmann::json{{"adjusted", adjusted}}.dump() << "\n";
    } else {
      std::printf("Holm-adjusted p:");
      for (size_t i = 0; i < adjusted.size(); ++i) {
        std::printf("%s %s -> %s", i == 0 ? "" : ",", text_number(values[i]).c_str(), text_number(adjusted[i]).c_str());
      }
      std::printf("\n");
    }
  });
}

}  // namespace

void add_stats_commands(CLI::App& app) {
  auto* stats = app.add_subcommand("stats", "Exact statistics for your own numbers");
  stats->require_subcommand(1);
  add_wilcoxon(*stats);
  add_signflip(*stats);
  add_fisher(*stats);
  add_holm(*stats);
}

}  // namespace pace::cli
