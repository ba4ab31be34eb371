// Hostile and corrupted files given to the readers: each ends in a pace::Error naming the
// file (never a signal, a hang or another exception type), and corruption of what pace wrote
// itself is found by the checksums and named with the episode and the key.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "core/error.h"
#include "data/episode_store.h"
#include "data/hdf5_guard.h"
#include "data/hdf5_io.h"
#include "data/labels_store.h"
#include "data/validation.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
const fs::path dir = testing_support::scratch_dir("hostile");
const fs::path hostile = fs::path(PACE_SOURCE_DIR) / "tests" / "data" / "hostile";

std::string read_bytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write_bytes(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

// Reads a store the way `pace data validate` does; returns the first error, "" if none.
std::string open_and_read_all(const std::string& path) {
  try {
    EpisodeReader reader(path);
    for (const auto& info : reader.episodes()) reader.read(info.name);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

class HostileFiles : public ::testing::Test {
 protected:
  void SetUp() override { ::setenv("PACE_HDF5_CHECK_TIMEOUT_S", "10", 1); }
};

TEST_F(HostileFiles, StoresThatCrashedOrHungLibhdf5AreOneError) {
  const std::string original = read_bytes(hostile / "original.h5");
  ASSERT_GT(original.size(), 1000u);
  std::ifstream patches(hostile / "patches.txt");
  std::string line;
  int files = 0;
  while (std::getline(patches, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream fields(line);
    std::string name, patch;
    fields >> name;
    std::string bytes = original;
    while (fields >> patch) {
      const size_t colon = patch.find(':');
      bytes.at(std::stoul(patch.substr(0, colon))) = static_cast<char>(std::stoi(patch.substr(colon + 1)));
    }
    const fs::path path = dir / (name + ".h5");
    write_bytes(path, bytes);
    const std::string error = open_and_read_all(path.string());
    EXPECT_NE(error.find(path.string()), std::string::npos) << name << ": " << error;
    ++files;
  }
  EXPECT_EQ(files, 4);
}

TEST_F(HostileFiles, RandomlyChangedBytesGiveAStoreOrAnError) {
  Dataset dataset;
  dataset.episodes.push_back(testing_support::make_episode(12, 1, true, 4));
  dataset.episodes.push_back(testing_support::make_episode(9, 2, false));
  dataset.info.masks["valid"] = {"demo_1"};
  const fs::path seed = dir / "seed.h5";
  save_dataset(seed.string(), dataset);
  const std::string original = read_bytes(seed);
  std::mt19937 rng(15);
  int errors = 0;
  for (int i = 0; i < 40; ++i) {
    std::string bytes = original;
    const int changes = 1 + static_cast<int>(rng() % 64);
    for (int c = 0; c < changes; ++c) bytes[rng() % bytes.size()] = static_cast<char>(rng() % 256);
    const fs::path path = dir / ("mutated_" + std::to_string(i) + ".h5");
    write_bytes(path, bytes);
    const std::string error = open_and_read_all(path.string());
    if (!error.empty()) {
      ++errors;
      EXPECT_EQ(error.rfind(path.string(), 0), 0u) << error;
      EXPECT_EQ(error.find('\n'), std::string::npos) << error;
    }
  }
  EXPECT_GT(errors, 20);  // nearly every change of a file this small is found
}

// Changes one byte of the first occurrence of `needle` in the file.
void corrupt_first(const fs::path& path, const std::string& needle) {
  std::string bytes = read_bytes(path);
  const size_t at = bytes.find(needle);
  ASSERT_NE(at, std::string::npos);
  bytes[at + 1] = static_cast<char>(bytes[at + 1] ^ 0x10);
  write_bytes(path, bytes);
}

std::string float_bytes(float value, int count) {
  std::string out;
  for (int i = 0; i < count; ++i) out.append(reinterpret_cast<const char*>(&value), sizeof value);
  return out;
}

TEST_F(HostileFiles, ChecksumsNameSilentCorruptionOfOurOwnStore) {
  Episode episode = testing_support::make_episode(20, 1, true);
  for (auto& a : episode.actions.values) a = 0.8125f;  // a pattern findable in the file
  const fs::path path = dir / "checksummed.h5";
  {
    EpisodeWriter writer = EpisodeWriter::create(path.string());
    writer.add(testing_support::make_episode(10, 2, true));
    writer.add(episode);
    writer.commit();
  }
  EXPECT_EQ(open_and_read_all(path.string()).find("checksum"), std::string::npos);
  corrupt_first(path, float_bytes(0.8125f, 8));
  // Still finite and in range: without the checksum this would read as valid data.
  EpisodeReader reader(path.string());
  reader.read("demo_0");
  try {
    reader.read("demo_1");
    FAIL() << "corrupted actions were read";
  } catch (const Error& e) {
    EXPECT_EQ(e.context().file, path.string());
    EXPECT_NE(e.context().episode.find("demo_1"), std::string::npos) << e.what();
    EXPECT_EQ(e.context().key, "actions");
    EXPECT_NE(e.message().find("checksum mismatch"), std::string::npos) << e.what();
  }
  ValidationReport report = validate_store(path.string());
  ASSERT_EQ(report.problems.size(), 1u);
  EXPECT_NE(report.problems[0].find("demo_1:actions: checksum mismatch"), std::string::npos) << report.problems[0];
}

TEST_F(HostileFiles, ChecksumsNameSilentCorruptionOfOurOwnLabels) {
  LabelsFile labels;
  labels.number_attrs["gamma"] = 1.0;
  labels.episodes["demo_0"].floats["cost_hat"] = std::vector<float>(16, 37.25f);
  labels.episodes["demo_0"].ints["condition"] = std::vector<int16_t>(16, 1);
  const fs::path path = dir / "labels.h5";
  write_labels(path.string(), labels);
  EXPECT_EQ(read_labels(path.string()).episodes.at("demo_0").floats.at("cost_hat")[3], 37.25f);
  corrupt_first(path, float_bytes(37.25f, 8));
  try {
    read_labels(path.string());
    FAIL() << "corrupted labels were read";
  } catch (const Error& e) {
    EXPECT_NE(e.context().episode.find("demo_0"), std::string::npos) << e.what();
    EXPECT_EQ(e.context().key, "cost_hat");
    EXPECT_NE(e.message().find("checksum mismatch"), std::string::npos) << e.what();
  }
}

TEST_F(HostileFiles, AStringAttributeWithManyValuesIsRefused) {
  // Reading it into one string overran the buffer (the hang of issue 15).
  const fs::path path = dir / "array_attr.h5";
  {
    H5::H5File file(path.string(), H5F_ACC_TRUNC);
    H5::Group data = file.createGroup("data");
    H5::StrType type(H5::PredType::C_S1, H5T_VARIABLE);
    hsize_t dims[1] = {3};
    const char* values[3] = {"a", "b", "c"};
    data.createAttribute("env_args", type, H5::DataSpace(1, dims)).write(type, values);
  }
  try {
    EpisodeReader reader(path.string());
    FAIL() << "read a store whose env_args holds three strings";
  } catch (const Error& e) {
    EXPECT_EQ(e.context().key, "env_args");
    EXPECT_NE(e.message().find("expected a scalar attribute"), std::string::npos) << e.what();
  }
}

// Found by fuzz/fuzz_labels: a few changed bytes made cost_hat's float type claim 524,292
// bytes an element, and H5Dread copied 2 MiB out of a 16-byte chunk (in this unguarded test
// process, a segfault or not depending on the heap). The reader refuses the type first.
TEST_F(HostileFiles, AFloatTypeClaimingHalfAMegabyteAnElementIsRefused) {
  const std::string path = (hostile / "labels_compact_overread.h5").string();
  try {
    read_labels(path);
    FAIL() << "read a labels file whose float type claims 524292 bytes an element";
  } catch (const Error& e) {
    EXPECT_EQ(e.context().file, path);
    EXPECT_NE(std::string(e.what()).find("data/demo_0/cost_hat"), std::string::npos) << e.what();
    EXPECT_NE(e.message().find("unsupported float of 524292 bytes"), std::string::npos) << e.what();
  }
}

// The same check, on types made with the library: what a sane file holds passes, the rest not.
TEST_F(HostileFiles, ElementTypesAreCheckedBeforeAnyConversion) {
  EXPECT_EQ(hdf5::unsafe_element_type(H5T_NATIVE_FLOAT), "");
  EXPECT_EQ(hdf5::unsafe_element_type(H5T_IEEE_F64BE), "");
  EXPECT_EQ(hdf5::unsafe_element_type(H5T_STD_I16LE), "");
  EXPECT_EQ(hdf5::unsafe_element_type(H5T_STD_U8LE), "");
  EXPECT_EQ(hdf5::unsafe_element_type(H5T_C_S1), "");
  hid_t wide = H5Tcopy(H5T_NATIVE_FLOAT);
  ASSERT_GE(H5Tset_size(wide, 12), 0);
  EXPECT_NE(hdf5::unsafe_element_type(wide).find("unsupported float of 12 bytes"), std::string::npos);
  H5Tclose(wide);
  hid_t odd = H5Tcopy(H5T_NATIVE_INT32);
  ASSERT_GE(H5Tset_size(odd, 3), 0);
  EXPECT_NE(hdf5::unsafe_element_type(odd).find("unsupported integer of 3 bytes"), std::string::npos);
  H5Tclose(odd);
  hid_t flag = H5Tenum_create(H5T_NATIVE_INT8);  // how h5py stores a numpy bool
  EXPECT_EQ(hdf5::unsafe_element_type(flag), "");
  H5Tclose(flag);
}

TEST_F(HostileFiles, AFileThatPassedIsNotWalkedAgainUntilItChanges) {
  const fs::path path = dir / "cached.h5";
  Dataset dataset;
  dataset.episodes.push_back(testing_support::make_episode(5, 1, true));
  save_dataset(path.string(), dataset);
  hdf5::forget_checked_files();
  const int64_t before = hdf5::contained_checks_run();
  { EpisodeReader first(path.string()); }
  { EpisodeReader second(path.string()); }
  load_dataset(path.string());
  EXPECT_EQ(hdf5::contained_checks_run(), before + 1);
  save_dataset(path.string(), dataset);  // a new file under the same name
  { EpisodeReader third(path.string()); }
  EXPECT_EQ(hdf5::contained_checks_run(), before + 2);
}

}  // namespace
}  // namespace pace
