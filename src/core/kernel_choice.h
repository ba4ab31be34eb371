#pragma once
// Which CPU kernels `pace` computes with (nn/compute_kernels.h says why it matters): by
// default the portable ones, LibTorch's AVX2 operators and OpenBLAS's Haswell GEMMs, which
// every x86-64 CPU with AVX2 and FMA (2013 on) runs alike, so that a config and a seed give
// the same figures on any such machine, the README's included. PACE_KERNELS=native lets
// LibTorch and OpenBLAS choose by the CPU (AVX-512 where there is one: other rounding, other
// figures). ATEN_CPU_CAPABILITY and OPENBLAS_CORETYPE, when set, are kept as they are.
//
// OpenBLAS reads OPENBLAS_CORETYPE once, when it is loaded, before main: to pin it the
// program sets it and executes itself again (/proc/self/exe, same arguments, same process).
// Under a tool that runs the program itself (valgrind without --trace-children=yes, an
// explicit `ld.so ./pace`), /proc/self/exe is the tool: set OPENBLAS_CORETYPE=Haswell (or
// PACE_KERNELS=native) beforehand, and nothing is re-executed.
// `pace` and every test program call it first (tests/support/test_main.cpp), so that a test
// and the `pace` it runs compute alike. Torch-free.
namespace pace {

// Called first in main(). Returns false (having printed one line) for a PACE_KERNELS value
// other than "portable" or "native"; may not return at all (the re-execution).
bool choose_kernels(char** argv);

}  // namespace pace
