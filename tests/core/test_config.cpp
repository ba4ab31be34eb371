#include <gtest/gtest.h>

#include "core/config.h"
#include "core/error.h"

namespace pace {
namespace {

struct ExampleConfig {
  int epochs = 10;
  double lr = 1e-3;
  std::string variant = "full";
  bool learned = false;
  std::vector<double> etas = {1.0};
};

ExampleConfig read_example(ConfigDocument& doc) {
  ExampleConfig cfg;
  ConfigSection s = doc.section("critic");
  s.read_positive("epochs", cfg.epochs);
  s.read_in_range("lr", cfg.lr, 0.0, 1.0, true, false);
  s.read("variant", cfg.variant);
  s.read("learned", cfg.learned);
  s.read("etas", cfg.etas);
  s.finish();
  doc.finish();
  return cfg;
}

TEST(Config, DefaultsSurviveAnEmptyDocument) {
  ConfigDocument doc;
  ExampleConfig cfg = read_example(doc);
  EXPECT_EQ(cfg.epochs, 10);
  EXPECT_DOUBLE_EQ(cfg.lr, 1e-3);
  EXPECT_EQ(cfg.variant, "full");
}

TEST(Config, OverlayReplacesOnlyGivenKeys) {
  auto doc = ConfigDocument::from_string("[critic]\nepochs = 3\nvariant = \"raw\"\netas = [0.5, 2]\n");
  ExampleConfig cfg = read_example(doc);
  EXPECT_EQ(cfg.epochs, 3);
  EXPECT_EQ(cfg.variant, "raw");
  EXPECT_DOUBLE_EQ(cfg.lr, 1e-3);
  ASSERT_EQ(cfg.etas.size(), 2u);
  EXPECT_DOUBLE_EQ(cfg.etas[1], 2.0);  // an integer in a number array reads as a number
}

TEST(Config, UnknownKeyIsAnErrorNamingIt) {
  auto doc = ConfigDocument::from_string("[critic]\nepochs = 3\nepohcs = 4\n", "quick.toml");
  try {
    read_example(doc);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "quick.toml:critic.epohcs: unknown config key");
  }
}

TEST(Config, UnknownSectionIsAnError) {
  auto doc = ConfigDocument::from_string("[critic]\n[critc]\nx = 1\n", "c.toml");
  EXPECT_THROW(read_example(doc), Error);
}

TEST(Config, WrongTypeAndRangeAreErrors) {
  auto doc = ConfigDocument::from_string("[critic]\nepochs = \"ten\"\n", "c.toml");
  try {
    read_example(doc);
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "c.toml:critic.epochs: expected an integer");
  }
  auto negative = ConfigDocument::from_string("[critic]\nepochs = -2\n", "c.toml");
  EXPECT_THROW(read_example(negative), Error);
  auto out_of_range = ConfigDocument::from_string("[critic]\nlr = 0.0\n", "c.toml");
  EXPECT_THROW(read_example(out_of_range), Error);
  // 2^32 + 3 into an int: it used to wrap to 3 and pass the positivity check.
  auto wraps = ConfigDocument::from_string("[critic]\nepochs = 4294967299\n", "c.toml");
  try {
    read_example(wraps);
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "c.toml:critic.epochs: integer out of range");
  }
}

TEST(Config, SyntaxErrorNamesTheLine) {
  try {
    ConfigDocument::from_string("[critic]\nepochs = = 3\n", "bad.toml");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.toml"), std::string::npos);
  }
}

TEST(Config, NestedSubsection) {
  auto doc = ConfigDocument::from_string("[policy.encoder]\nwidth = 64\n");
  ConfigSection policy = doc.section("policy");
  ConfigSection encoder = policy.subsection("encoder");
  int width = 0;
  encoder.read("width", width);
  encoder.finish();
  policy.finish();
  doc.finish();
  EXPECT_EQ(width, 64);
}

}  // namespace
}  // namespace pace
