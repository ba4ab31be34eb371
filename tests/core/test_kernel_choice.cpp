// src/core/kernel_choice: `pace` pins the portable kernels unless PACE_KERNELS=native, keeps a
// user's own choice, and refuses another PACE_KERNELS value in one line. Read off `pace
// --version`, which names the kernels it computes with.
#include <gtest/gtest.h>

#include <string>

#include "support/run_command.h"

using pace::testing_support::run_command;

namespace {

const std::string kPace = PACE_BINARY;
// The test program itself runs pinned (tests/support/test_main.cpp): start each `pace` from
// an environment without the two variables, as a user's shell would.
const std::string kClean = "env -u ATEN_CPU_CAPABILITY -u OPENBLAS_CORETYPE -u PACE_KERNELS ";

bool cpu_has_avx2_fma() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
  return false;
#endif
}

bool cpu_has_avx512() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
         __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq");
#else
  return false;
#endif
}

TEST(KernelChoice, ThePortableKernelsByDefault) {
  if (!cpu_has_avx2_fma()) GTEST_SKIP() << "no AVX2 and FMA: native kernels";
  auto r = run_command(kClean + kPace + " --version");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("pace 0.1.0"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("LibTorch AVX2 kernels"), std::string::npos) << r.output;
#ifdef PACE_EXPECT_OPENMP_BLAS  // OpenBLAS (DYNAMIC_ARCH) is the BLAS: it names its kernels
  EXPECT_NE(r.output.find("OpenBLAS Haswell kernels"), std::string::npos) << r.output;
#endif
}

TEST(KernelChoice, AUsersOwnChoiceIsKept) {
  if (!cpu_has_avx2_fma()) GTEST_SKIP() << "no AVX2 and FMA: native kernels";
  auto r = run_command(kClean + "OPENBLAS_CORETYPE=Sandybridge ATEN_CPU_CAPABILITY=default " + kPace + " --version");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("LibTorch DEFAULT kernels"), std::string::npos) << r.output;
#ifdef PACE_EXPECT_OPENMP_BLAS
  EXPECT_NE(r.output.find("OpenBLAS Sandybridge kernels"), std::string::npos) << r.output;
#endif
}

TEST(KernelChoice, NativeLetsTheLibrariesChoose) {
  if (!cpu_has_avx512()) GTEST_SKIP() << "native and portable kernels may coincide on a CPU without AVX-512";
  auto r = run_command(kClean + "PACE_KERNELS=native " + kPace + " --version");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // OpenBLAS's AVX-512 kernel sets (SkylakeX, Cooperlake, SapphireRapids) are not Haswell's.
  EXPECT_NE(r.output.find("kernels: "), std::string::npos) << r.output;
#ifdef PACE_EXPECT_OPENMP_BLAS
  EXPECT_EQ(r.output.find("OpenBLAS Haswell kernels"), std::string::npos) << r.output;
#else
  GTEST_SKIP() << "not the OpenMP OpenBLAS: its kernels have no name to compare";
#endif
}

TEST(KernelChoice, AnotherValueIsRefusedInOneLine) {
  auto r = run_command(kClean + "PACE_KERNELS=fastest " + kPace + " --version");
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(r.output, "pace: error: PACE_KERNELS: must be portable or native, got 'fastest'\n");
}

}  // namespace
