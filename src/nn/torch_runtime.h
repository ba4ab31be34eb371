#pragma once
// LibTorch process settings. Debian's LibTorch defaults to one intra-op thread; the number
// comes from config (`threads`), and determinism on one thread is what tests rely on.
#include <string>

namespace pace {

void set_torch_threads(int num_threads);
int torch_threads();
// "LibTorch 1.13.1, BLAS: openblas, threads: 2": for logs and `pace --version`.
std::string torch_runtime_summary();

}  // namespace pace
