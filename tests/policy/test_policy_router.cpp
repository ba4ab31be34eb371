// The PPD router: prcfg at or below the boundary, facd above, re-decided every round.
#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "core/config.h"
#include "core/error.h"
#include "policy/policy_config.h"
#include "policy/router.h"

namespace pace {
namespace {

TEST(PolicyRouter, AtAndBelowBoundaryChoosesPrcfgAboveFacd) {
  RouterConfig config;  // boundary 0.5
  EXPECT_EQ(route_objective(0.5, config).choice, PolicyObjective::kPrcfg);   // "at or below"
  EXPECT_EQ(route_objective(0.49, config).choice, PolicyObjective::kPrcfg);
  EXPECT_EQ(route_objective(0.0, config).choice, PolicyObjective::kPrcfg);
  EXPECT_EQ(route_objective(0.5000001, config).choice, PolicyObjective::kFacd);
  EXPECT_EQ(route_objective(1.0, config).choice, PolicyObjective::kFacd);
  config.boundary = 0.7;
  EXPECT_EQ(route_objective(0.6, config).choice, PolicyObjective::kPrcfg);
  EXPECT_EQ(route_objective(0.71, config).choice, PolicyObjective::kFacd);
}

TEST(PolicyRouter, ReversesWhenSuccessFallsBack) {
  RouterConfig config;
  const std::vector<double> rounds = {0.3, 0.62, 0.45, 0.8};
  const std::vector<PolicyObjective> expect = {PolicyObjective::kPrcfg, PolicyObjective::kFacd, PolicyObjective::kPrcfg,
                                               PolicyObjective::kFacd};
  for (size_t r = 0; r < rounds.size(); ++r) {
    RouterDecision d = route_objective(rounds[r], config, static_cast<int64_t>(r + 1));
    EXPECT_EQ(d.choice, expect[r]) << "round " << r + 1;
    EXPECT_EQ(d.round, static_cast<int64_t>(r + 1));
  }
}

TEST(PolicyRouter, AveragesTasksAndRecordsInputs) {
  RouterConfig config;
  // Mean over tasks (0.9 + 0.2 + 0.3) / 3 = 0.4667: prcfg, though one task is far above.
  RouterDecision d = route_objective(std::map<int64_t, double>{{0, 0.9}, {1, 0.2}, {2, 0.3}}, config, 3);
  EXPECT_EQ(d.choice, PolicyObjective::kPrcfg);
  EXPECT_NEAR(d.success_rate, 1.4 / 3.0, 1e-12);
  RouterDecision back = RouterDecision::from_json(d.to_json());
  EXPECT_EQ(back.choice, d.choice);
  EXPECT_EQ(back.round, 3);
  EXPECT_DOUBLE_EQ(back.boundary, 0.5);
  EXPECT_DOUBLE_EQ(back.success_rate, d.success_rate);
  ASSERT_EQ(back.task_success.size(), 3u);
  EXPECT_DOUBLE_EQ(back.task_success.at(0), 0.9);
  EXPECT_EQ(back.reason, d.reason);
  EXPECT_NE(d.to_json().find("\"choice\":\"prcfg\""), std::string::npos);
}

TEST(PolicyRouter, RejectsRatesOutsideTheUnitInterval) {
  RouterConfig config;
  EXPECT_THROW(route_objective(-0.1, config), Error);
  EXPECT_THROW(route_objective(1.1, config), Error);
  EXPECT_THROW(route_objective(std::nan(""), config), Error);
  EXPECT_THROW(route_objective(std::map<int64_t, double>{}, config), Error);
  config.boundary = 2.0;
  EXPECT_THROW(route_objective(0.5, config), Error);
}

TEST(PolicyConfigNames, GuidanceNeedsTrainedBranches) {
  // FACD guidance on a PR-CFG policy is refused; PR-CFG guidance on a FACD policy is fine.
  GuidanceRule facd;
  facd.kind = GuidanceKind::kFacd;
  EXPECT_THROW(check_guidance_supported(trained_branches(PolicyObjective::kPrcfg), facd, "p.pt"), Error);
  GuidanceRule positive;
  positive.kind = GuidanceKind::kPositive;
  EXPECT_NO_THROW(check_guidance_supported(trained_branches(PolicyObjective::kFacd), positive, "p.pt"));
  EXPECT_THROW(check_guidance_supported(trained_branches(PolicyObjective::kSft), positive, "p.pt"), Error);
  EXPECT_EQ(ConditionBranches::from_string("none,negative").to_string(), "none,negative");
  EXPECT_EQ(parse_guidance("recap"), GuidanceKind::kPositive);
  EXPECT_THROW(parse_objective("cfg"), Error);
}

TEST(PolicyConfigNames, JsonRoundTripAndOverlay) {
  PolicyConfig c;
  ConfigDocument doc = ConfigDocument::from_string("[policy]\nobjective = \"facd\"\nchunk_len = 8\nhidden = [32, 16]\neta_minus = 0.25\n");
  ConfigSection s = doc.section("policy");
  c.overlay(s);
  EXPECT_EQ(c.objective, PolicyObjective::kFacd);
  EXPECT_EQ(c.chunk_len, 8);
  PolicyConfig back = PolicyConfig::from_json(c.to_json());
  EXPECT_EQ(back.to_json(), c.to_json());
  EXPECT_EQ(back.hidden, (std::vector<int64_t>{32, 16}));
  EXPECT_DOUBLE_EQ(back.guidance.eta_minus, 0.25);
  ConfigDocument typo = ConfigDocument::from_string("[policy]\nbeta_poss = 2.0\n");
  ConfigSection t = typo.section("policy");
  PolicyConfig d;
  EXPECT_THROW(d.overlay(t), Error);
}

}  // namespace
}  // namespace pace

namespace pace {
namespace {

TEST(GuidanceOverrides, KeepStoredValuesUnlessGiven) {
  GuidanceRule stored;
  stored.kind = GuidanceKind::kPositive;
  stored.eta = 1.5;
  stored.eta_plus = 2.0;
  stored.eta_minus = 0.25;
  GuidanceRule same = override_guidance(stored, GuidanceOverrides{}, "p.pt");
  EXPECT_EQ(same.kind, GuidanceKind::kPositive);
  EXPECT_DOUBLE_EQ(same.eta, 1.5);
  EXPECT_DOUBLE_EQ(same.eta_minus, 0.25);
  GuidanceOverrides overrides;
  overrides.kind = "facd";
  overrides.eta_minus = 0.75;
  GuidanceRule changed = override_guidance(stored, overrides, "p.pt");
  EXPECT_EQ(changed.kind, GuidanceKind::kFacd);
  EXPECT_DOUBLE_EQ(changed.eta_plus, 2.0);
  EXPECT_DOUBLE_EQ(changed.eta_minus, 0.75);
  GuidanceOverrides negative;
  negative.eta = -1.0;
  try {
    override_guidance(stored, negative, "p.pt");
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "p.pt:--eta: guidance weights must be in [0, 1000], --eta is -1.000000");
  }
  // The command line's range is the config's: what a config refuses, a flag refuses too.
  GuidanceOverrides huge;
  huge.eta_minus = kMaxGuidanceWeight * 2;
  EXPECT_THROW(override_guidance(stored, huge, "p.pt"), Error);
  huge.eta_minus = kMaxGuidanceWeight;
  EXPECT_DOUBLE_EQ(override_guidance(stored, huge, "p.pt").eta_minus, kMaxGuidanceWeight);
  GuidanceOverrides bad_kind;
  bad_kind.kind = "cfg";
  try {
    override_guidance(stored, bad_kind, "p.pt");
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "guidance: unknown guidance 'cfg' (valid: none, prcfg, facd, recap)");
  }
}

}  // namespace
}  // namespace pace
