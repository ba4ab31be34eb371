#pragma once
// The two builds of the native element-wise loops (nn/mlp_kernel.cpp,
// nn/temporal_encoder_kernel.cpp), chosen once by the CPU: AVX2 with FMA (every x86-64 CPU
// since 2013, the kernels core/kernel_choice.h pins for LibTorch and OpenBLAS) and the
// baseline SSE2. A loop body is written once (PACE_VECTOR_INLINE, nn/vector_math.h) and
// instantiated in a function marked PACE_AVX2_FMA and in a plain one; use_avx2_fma() says
// which to call. Every CPU with AVX2 and FMA runs the same build, so computes the same bits.
// Torch-free.

#if defined(__GNUC__) && defined(__x86_64__)
#define PACE_AVX2_FMA __attribute__((target("avx2,fma")))
// AVX2 without FMA, for a loop that must round exactly as its baseline build does: with no
// fused multiply-add instruction at hand the compiler cannot contract a * b + c, so the
// per-element results of IEEE adds, multiplies, divides and square roots are the same bits
// (nn/adamw_kernel.cpp: the optimiser of both the fused and the LibTorch paths). Chosen by
// use_avx2_fma() all the same.
#define PACE_AVX2 __attribute__((target("avx2")))
#else
#define PACE_AVX2_FMA
#define PACE_AVX2
#endif

namespace pace::nn {

// Whether this CPU runs the AVX2 + FMA builds (false off x86-64 GCC/Clang). Defined in
// nn/mlp_kernel.cpp; the answer is computed once.
bool use_avx2_fma();

}  // namespace pace::nn
