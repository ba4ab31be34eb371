// Records through the byte collectives (dist/packed_bytes.h): a field list written once packs
// and unpacks a record exactly (NaNs and negative integers included), and bytes cut short are
// one pace::Error naming what they were.
#include "dist/packed_bytes.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "core/error.h"

namespace pace {
namespace {

struct Record {
  std::string name;
  int64_t task = 0;
  int outcome = 0;
  std::vector<double> costs;
  std::vector<int16_t> phases;
  std::map<std::string, std::vector<float>> columns;
};

const auto record_fields = [](auto& v, auto& r) {
  v(r.name);
  v(r.task);
  v(r.outcome);
  v(r.costs);
  v(r.phases);
  v(r.columns);
};

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

TEST(PackedBytes, ARecordRoundTripsExactlyThroughItsFieldList) {
  Record a{"demo_3", -7, 1, {1.5, std::numeric_limits<double>::quiet_NaN(), -0.0}, {-1, 0, 2},
           {{"cost_hat", {0.25f, std::numeric_limits<float>::quiet_NaN()}}, {"progress", {}}}};
  Record b{"", 12, 0, {}, {}, {}};
  dist::PackedBytes out;
  dist::pack_record(out, a, record_fields);
  dist::pack_record(out, b, record_fields);
  // The layout is the plain calls' (one place decides it): a count and the bytes of the name first.
  dist::PackedBytes by_hand;
  by_hand.text("demo_3");
  EXPECT_EQ(out.bytes().substr(0, by_hand.bytes().size()), by_hand.bytes());

  dist::UnpackedBytes in(out.bytes(), "the test's records");
  const Record a2 = dist::unpack_record<Record>(in, record_fields);
  const Record b2 = dist::unpack_record<Record>(in, record_fields);
  EXPECT_TRUE(in.done());
  EXPECT_EQ(a2.name, a.name);
  EXPECT_EQ(a2.task, -7);
  EXPECT_EQ(a2.outcome, 1);
  EXPECT_TRUE(same_bits(a2.costs, a.costs));
  EXPECT_EQ(a2.phases, a.phases);
  ASSERT_EQ(a2.columns.size(), 2u);
  EXPECT_EQ(a2.columns.at("cost_hat")[0], 0.25f);
  EXPECT_TRUE(std::isnan(a2.columns.at("cost_hat")[1]));
  EXPECT_TRUE(a2.columns.at("progress").empty());
  EXPECT_EQ(b2.task, 12);
  EXPECT_TRUE(b2.name.empty() && b2.costs.empty() && b2.columns.empty());

  // Cut short anywhere: one error naming what the bytes were, never a read past the end.
  for (size_t cut : {size_t{0}, size_t{5}, out.bytes().size() / 2, out.bytes().size() - 1}) {
    const std::string shorter = out.bytes().substr(0, cut);
    dist::UnpackedBytes partial(shorter, "the test's records");
    try {
      dist::unpack_record<Record>(partial, record_fields);
      dist::unpack_record<Record>(partial, record_fields);
      ADD_FAILURE() << "read " << cut << " bytes as two whole records";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("the test's records arrived cut short"), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace pace
