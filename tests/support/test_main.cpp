// main() of every test program: the kernels `pace` computes with (core/kernel_choice.h), then
// GoogleTest.
#include <gtest/gtest.h>

#include "core/kernel_choice.h"

int main(int argc, char** argv) {
  if (!pace::choose_kernels(argv)) return 1;
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
