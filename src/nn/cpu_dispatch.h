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
#else
#define PACE_AVX2_FMA
#endif

namespace pace::nn {

// Whether this CPU runs the AVX2 + FMA builds (false off x86-64 GCC/Clang). Defined in
// nn/mlp_kernel.cpp; the answer is computed once.
bool use_avx2_fma();

}  // namespace pace::nn
