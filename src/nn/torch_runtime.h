#pragma once
// LibTorch process settings: one thread pool for LibTorch and its BLAS.
//
// LibTorch parallelises with OpenMP (libgomp). Debian's default OpenBLAS (openblas-pthread)
// keeps a second pool of its own, sized to every core whatever LibTorch is told, whose
// threads spin between GEMMs beside LibTorch's: on 2 cores that made one LibTorch thread
// 2.8x slower and two threads slower still. The build links the OpenMP OpenBLAS
// (libopenblas0-openmp, selected by the executables' RPATH, see CMakeLists.txt), which runs
// its GEMMs on LibTorch's own OpenMP threads and follows omp_set_num_threads. Should a
// pthread OpenBLAS be loaded anyway, set_torch_threads pins its pool to one thread, so that
// there is never a second spinning pool; GEMMs then run on one core.
//
// The number of threads comes from config (`threads`, `--threads`); results do not depend on
// it beyond float summation order, and determinism on one thread is what tests rely on.
#include <string>

namespace pace {

// Sets LibTorch's intra-op threads (and the BLAS's, which follow them); nothing when the count
// is already `num_threads`.
void set_torch_threads(int num_threads);
int torch_threads();

// How the loaded BLAS runs in parallel.
enum class BlasThreading {
  kUnknown,     // not OpenBLAS (or too old to say)
  kSequential,  // OpenBLAS built without threads
  kPthread,     // OpenBLAS with its own pthread pool (pinned to one thread by set_torch_threads)
  kOpenMp,      // OpenBLAS on LibTorch's OpenMP pool: the configuration this program is built for
};
BlasThreading blas_threading();
std::string blas_threading_name(BlasThreading threading);
// OpenBLAS's kernel set ("Haswell", "SkylakeX": openblas_get_corename), "unknown" for another BLAS.
std::string blas_core();
// Threads the BLAS would use for a GEMM issued outside a parallel region now (-1: unknown).
int blas_threads();

// "LibTorch 1.13.1, BLAS openblas (OpenMP), intra-op threads 2": for logs and `pace --version`.
std::string torch_runtime_summary();

}  // namespace pace
