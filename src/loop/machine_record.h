#pragma once
// RUN/machine.json: the CPU kernels (nn/compute_kernels.h) that each start of `pace loop` on a
// run folder ran on, first start first. A resumed run that changed kernels mixes two rounding
// behaviours, and `pace report` says so. Written by the root rank; a multi-machine run records
// the root's kernels only. Torch-free.
//
//   {"starts": [{"cpu": "...", "torch_kernels": "AVX512", "blas_core": "SkylakeX"}]}
#include <string>
#include <vector>

#include "nn/compute_kernels.h"

namespace pace::loop {

std::string machine_record_path(const std::string& run_dir);

// The recorded kernels, first start first; empty when the folder has no record (runs before
// it existed). A record that does not parse is a pace::Error naming the file.
std::vector<ComputeKernels> read_machine_record(const std::string& run_dir);

// The same rounding: the same LibTorch and OpenBLAS kernels, whatever the CPU's name.
bool same_kernels(const ComputeKernels& a, const ComputeKernels& b);

// Adds `kernels` to the record (atomically) unless the last start ran on the same CPU and
// kernels. `resumed`: the folder held a run before this start; without a record (a run from
// before the record existed) its earlier starts are entered as unknown kernels. Returns true
// when the last start ran on other kernels (so this start changes the rounding).
bool add_to_machine_record(const std::string& run_dir, const ComputeKernels& kernels, bool resumed);

}  // namespace pace::loop
