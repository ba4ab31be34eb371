// libFuzzer harness: the config parser. The input is a TOML document overlaid onto the
// critic, policy and credit structs (what `--config` does), and the same bytes are read as
// the JSON configuration a checkpoint carries. Only configs or pace::Errors may come out.
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/config.h"
#include "core/error.h"
#include "credit/credit_labels.h"
#include "critic/critic_config.h"
#include "policy/policy_config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    pace::ConfigDocument doc = pace::ConfigDocument::from_string(text, "fuzz.toml");
    pace::CriticConfig critic;
    pace::ConfigSection critic_section = doc.section("critic");
    critic.overlay(critic_section);
    pace::PolicyConfig policy;
    pace::ConfigSection policy_section = doc.section("policy");
    policy.overlay(policy_section);
    pace::CreditConfig credit;
    pace::ConfigSection credit_section = doc.section("credit");
    credit.overlay(credit_section);
    doc.finish();
  } catch (const pace::Error&) {
  }
  try {
    (void)pace::CriticConfig::from_json(text);
  } catch (const pace::Error&) {
  }
  try {
    (void)pace::PolicyConfig::from_json(text);
  } catch (const pace::Error&) {
  }
  return 0;
}
