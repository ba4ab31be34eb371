// `pace stats ...` end to end: runs the built program, parses its --json output, and checks
// that bad input gives one error line and a non-zero exit.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

namespace {

struct CommandRun {
  int exit_code = -1;
  std::string out;  // stdout and stderr together
};

CommandRun run_pace(const std::string& args) {
  CommandRun run;
  const std::string command = std::string(PACE_BINARY) + " " + args + " 2>&1";
  FILE* pipe = popen(command.c_str(), "r");
  if (pipe == nullptr) return run;
  std::array<char, 4096> buffer{};
  size_t got = 0;
  while ((got = fread(buffer.data(), 1, buffer.size(), pipe)) > 0) run.out.append(buffer.data(), got);
  const int status = pclose(pipe);
  run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return run;
}

nlohmann::json run_json(const std::string& args) {
  const CommandRun run = run_pace(args);
  EXPECT_EQ(run.exit_code, 0) << run.out;
  return nlohmann::json::parse(run.out);
}

int count_lines(const std::string& text) {
  int lines = 0;
  for (char c : text) lines += c == '\n';
  return lines;
}

TEST(StatsCli, WilcoxonPaperFigure) {
  const auto j = run_json("stats wilcoxon --a 90,85,70,95,60,80,75,88,100,50 --b 80,80,60,90,40,75,70,80,100,50 --json");
  EXPECT_EQ(j.at("W").get<double>(), 0.0);
  EXPECT_EQ(j.at("n").get<int>(), 8);
  EXPECT_EQ(j.at("p").get<double>(), 2.0 / 256.0);
}

TEST(StatsCli, SignFlipPaperFigure) {
  const auto j = run_json("stats signflip --a 0.9,0.8,0.85,0.7,0.95,0.6,0.75,0.88,0.92 "
                          "--b 0.8,0.7,0.8,0.6,0.9,0.5,0.7,0.8,0.9 --json");
  EXPECT_EQ(j.at("p").get<double>(), 2.0 / 512.0);
}

TEST(StatsCli, HolmPaperFigure) {
  const auto j = run_json("stats holm --p 0.00390625,0.00390625,0.00390625,0.00390625 --json");
  ASSERT_EQ(j.at("adjusted").size(), 4u);
  for (const auto& p : j.at("adjusted")) EXPECT_DOUBLE_EQ(p.get<double>(), 0.015625);
}

// Expected value from tests/reference/statistics_reference.py ("fisher tea_3_1_1_3").
TEST(StatsCli, FisherJsonAndInfiniteOddsRatio) {
  const auto j = run_json("stats fisher --table 3,1,1,3 --json");
  EXPECT_NEAR(j.at("p").get<double>(), 0.48571428571428571, 1e-12);
  EXPECT_DOUBLE_EQ(j.at("odds_ratio").get<double>(), 9.0);
  const auto zero = run_json("stats fisher --table 10,0,3,7 --json");
  EXPECT_TRUE(zero.at("odds_ratio").is_null());  // JSON has no infinity
}

TEST(StatsCli, TextOutputAndHelpExample) {
  const CommandRun text = run_pace("stats wilcoxon --a 1,2,3 --b 0,0,0");
  EXPECT_EQ(text.exit_code, 0);
  EXPECT_NE(text.out.find("p = 0.25"), std::string::npos) << text.out;
  const CommandRun help = run_pace("stats fisher --help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.out.find("Example: pace stats fisher"), std::string::npos) << help.out;
}

TEST(StatsCli, BadInputIsOneErrorLine) {
  const char* bad[] = {
      "stats wilcoxon --a 1,2,3 --b 1,2",        // different lengths
      "stats signflip --a 1,x,3 --b 1,2,3",      // not a number
      "stats fisher --table 3,-1,2,4",           // negative count
      "stats fisher --table 3,1,2",              // not four cells
      "stats holm --p 0.2,1.5",                  // p outside [0, 1]
      "stats wilcoxon --a 1,,3 --b 1,2,3",       // empty value
  };
  for (const char* args : bad) {
    const CommandRun run = run_pace(args);
    EXPECT_NE(run.exit_code, 0) << args;
    EXPECT_EQ(count_lines(run.out), 1) << args << "\n" << run.out;
    EXPECT_EQ(run.out.rfind("pace: error: ", 0), 0u) << run.out;
  }
}

}  // namespace
