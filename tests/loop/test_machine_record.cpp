// src/loop/machine_record: RUN/machine.json keeps one entry per change of CPU or kernels, tells
// a change of kernels once, and a record that does not parse is refused naming the file.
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

TEST_F(MachineRecord, OneEntryPerChangeAndAWarningOnlyWhenTheKernelsChange) {
  const std::string run = dir_.string();
  EXPECT_TRUE(loop::read_machine_record(run).empty());
  EXPECT_FALSE(loop::add_to_machine_record(run, kA, /*resumed=*/false));
  EXPECT_FALSE(loop::add_to_machine_record(run, kA, true));  // resumed on the same kernels
  ASSERT_EQ(loop::read_machine_record(run), (std::vector<ComputeKernels>{kA}));
  EXPECT_TRUE(loop::add_to_machine_record(run, kB, true));   // resumed elsewhere: told once
  EXPECT_FALSE(loop::add_to_machine_record(run, kB, true));  // and not again on the same kernels
  const ComputeKernels a_elsewhere{"CPU C", kA.torch_kernels, kA.blas_core};
  EXPECT_TRUE(loop::add_to_machine_record(run, a_elsewhere, true));  // back to A's kernels: a change
  const ComputeKernels a_again{"CPU D", kA.torch_kernels, kA.blas_core};
  EXPECT_FALSE(loop::add_to_machine_record(run, a_again, true));  // another CPU, the same kernels
  EXPECT_EQ(loop::read_machine_record(run), (std::vector<ComputeKernels>{kA, kB, a_elsewhere, a_again}));
}

TEST_F(MachineRecord, ARunFromBeforeTheRecordStartsWithUnknownKernels) {
  const std::string run = dir_.string();
  EXPECT_TRUE(loop::add_to_machine_record(run, kA, /*resumed=*/true));
  const auto starts = loop::read_machine_record(run);
  ASSERT_EQ(starts.size(), 2u);
  EXPECT_EQ(starts[0].torch_kernels, "unknown");
  EXPECT_EQ(starts[0].blas_core, "unknown");
  EXPECT_EQ(starts[1], kA);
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
  EXPECT_THROW(loop::add_to_machine_record(run, kA, true), Error);
  {
    std::ofstream f(loop::machine_record_path(run));
    f << R"({"starts": "AVX2"})";
  }
  EXPECT_THROW(loop::read_machine_record(run), Error);
}

}  // namespace
