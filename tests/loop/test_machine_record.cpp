// src/loop/machine_record: RUN/machine.json keeps one entry per change of kernels, and a
// record that does not parse is refused naming the file.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "core/error.h"
#include "loop/machine_record.h"

namespace fs = std::filesystem;
using namespace pace;

namespace {

class MachineRecord : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("pace_machine_record_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

const ComputeKernels kA{"CPU A", "AVX2", "Haswell"};
const ComputeKernels kB{"CPU B", "AVX512", "SkylakeX"};

TEST_F(MachineRecord, OneEntryPerChangeOfKernels) {
  const std::string run = dir_.string();
  EXPECT_TRUE(loop::read_machine_record(run).empty());  // a folder from before the record
  EXPECT_FALSE(loop::add_to_machine_record(run, kA));
  EXPECT_FALSE(loop::add_to_machine_record(run, kA));  // resumed on the same kernels
  ASSERT_EQ(loop::read_machine_record(run), (std::vector<ComputeKernels>{kA}));
  EXPECT_TRUE(loop::add_to_machine_record(run, kB));   // resumed elsewhere
  EXPECT_TRUE(loop::add_to_machine_record(run, kB));   // still mixed, nothing added
  EXPECT_TRUE(loop::add_to_machine_record(run, kA));   // and back
  EXPECT_EQ(loop::read_machine_record(run), (std::vector<ComputeKernels>{kA, kB, kA}));
}

TEST_F(MachineRecord, AMalformedRecordIsRefusedNamingTheFile) {
  const std::string run = dir_.string();
  {
    std::ofstream f(loop::machine_record_path(run));
    f << R"({"starts": [{"cpu": "x"}]})";
  }
  try {
    loop::read_machine_record(run);
    FAIL() << "a record without kernels was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("machine.json"), std::string::npos) << e.what();
  }
  EXPECT_THROW(loop::add_to_machine_record(run, kA), Error);
}

}  // namespace
