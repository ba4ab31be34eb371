// `pace` itself (src/cli/main.cpp): the main help lists every verb of every group, and an
// unknown verb is an error even when --help follows it.
#include <gtest/gtest.h>

#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "support/run_command.h"

namespace pace {
namespace {

using testing_support::run_command;
const std::string pace_bin = PACE_BINARY;

// The "Subcommands:" section of a help page: name -> the rest of its line.
std::map<std::string, std::string> subcommands_in_help(const std::string& help) {
  std::map<std::string, std::string> found;
  std::istringstream in(help.substr(help.find("Subcommands:") == std::string::npos ? help.size()
                                                                                   : help.find("Subcommands:")));
  std::string line;
  std::getline(in, line);  // the heading
  while (std::getline(in, line)) {
    if (line.rfind("  ", 0) != 0) break;
    if (line.size() > 2 && line[2] == ' ') continue;  // a description's next line
    std::istringstream words(line);
    std::string name;
    words >> name;
    std::string rest;
    std::getline(words, rest);
    if (!name.empty()) found[name] = rest;
  }
  return found;
}

TEST(Main, HelpListsEveryVerbOfEachGroupAsTheGroupsOwnHelpDoes) {
  const auto main_help = run_command(pace_bin + " --help");
  ASSERT_EQ(main_help.exit_code, 0) << main_help.output;
  const auto groups = subcommands_in_help(main_help.output);
  ASSERT_GE(groups.size(), 10u) << main_help.output;
  int groups_with_verbs = 0;
  for (const auto& [group, line] : groups) {
    const auto group_help = run_command(pace_bin + " " + group + " --help");
    ASSERT_EQ(group_help.exit_code, 0) << group << ": " << group_help.output;
    const auto verbs = subcommands_in_help(group_help.output);
    if (verbs.empty()) continue;
    ++groups_with_verbs;
    std::string listed;
    for (const auto& [verb, unused] : verbs) listed += (listed.empty() ? "" : ", ") + verb;
    for (const auto& [verb, unused] : verbs) {
      // Each verb appears as a word of the group's line (", verb" or ": verb").
      const bool there = line.find(": " + verb) != std::string::npos || line.find(", " + verb) != std::string::npos;
      EXPECT_TRUE(there) << "pace --help's line for '" << group << "' lacks '" << verb << "': " << line
                         << " (the group has " << listed << ")";
    }
  }
  EXPECT_GE(groups_with_verbs, 6);
  // The verbs issue 32's reader missed.
  EXPECT_NE(groups.at("data").find("features"), std::string::npos) << groups.at("data");
  EXPECT_NE(groups.at("data").find("annotate"), std::string::npos) << groups.at("data");
  EXPECT_NE(groups.at("credit").find("export"), std::string::npos) << groups.at("credit");
}

TEST(Main, AnUnknownVerbIsAnErrorEvenWithHelp) {
  for (const std::string& line : {std::string("frobnicate --help"), std::string("frobnicate"),
                                  std::string("data frobnicate --help"), std::string("--log-level warn frobnicate -h")}) {
    const auto r = run_command(pace_bin + " " + line);
    EXPECT_EQ(r.exit_code, 1) << line << ": " << r.output;
    EXPECT_NE(r.output.find("pace: error: unknown command '"), std::string::npos) << line << ": " << r.output;
    EXPECT_NE(r.output.find("frobnicate'"), std::string::npos) << line << ": " << r.output;
    EXPECT_EQ(r.output.find("Subcommands:"), std::string::npos) << line << ": no help page: " << r.output;
  }
  // Known verbs with options before them, values included, still reach their help.
  const auto ok = run_command(pace_bin + " --log-level warn data inspect --help");
  EXPECT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_NE(ok.output.find("inspect"), std::string::npos) << ok.output;
  // After `--` comes another command line: pace launch checks it on its own.
  const auto launch_help = run_command(pace_bin + " launch --help");
  EXPECT_EQ(launch_help.exit_code, 0) << launch_help.output;
}

}  // namespace
}  // namespace pace
