target_sources(pace_base PRIVATE
  adamw_kernel.cpp
  layer_norm_kernel.cpp
  lr_schedule.cpp
  mlp_kernel.cpp
  observation_layout.cpp
  packed_gemm.cpp
  temporal_encoder_kernel.cpp
  window_attention_kernel.cpp)
target_sources(pace_learning PRIVATE
  checkpoint.cpp
  compute_kernels.cpp
  data_parallel_shards.cpp
  fused_adamw.cpp
  fused_mlp.cpp
  gather_rows.cpp
  mean_word_embedding.cpp
  mlp.cpp
  observation_encoder.cpp
  torch_runtime.cpp
  visual_features.cpp
  weight_average.cpp
  window_attention.cpp)
# The AdamW loops vectorise their square roots only without errno (nothing reads it there).
set_source_files_properties(adamw_kernel.cpp TARGET_DIRECTORY pace_base PROPERTIES COMPILE_OPTIONS -fno-math-errno)
# The attention loops' selects (padding, the exp's range) vectorise only if a float comparison
# may be evaluated unconditionally: no code here reads errno or the floating-point exception flags.
set_source_files_properties(window_attention_kernel.cpp TARGET_DIRECTORY pace_base
  PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-fno-trapping-math")
# The fused MLP's element-wise passes (bias, GELU and its derivative) vectorise under the same
# conditions as the attention loops. Its GEMMs call OpenBLAS's cblas_sgemm: the library LibTorch
# itself loads (libopenblas.so.0; the executables find the OpenMP build through their RPATH).
set_source_files_properties(mlp_kernel.cpp TARGET_DIRECTORY pace_base
  PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-fno-trapping-math")
# The critic's fused TempEnc for labelling: LayerNorm, softmax and GELU passes, the same conditions.
set_source_files_properties(temporal_encoder_kernel.cpp TARGET_DIRECTORY pace_base
  PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-fno-trapping-math")
find_library(PACE_OPENBLAS_LIBRARY NAMES libopenblas.so.0 openblas
             PATHS ${PACE_OPENBLAS_OPENMP_DIR} /usr/lib/${CMAKE_LIBRARY_ARCHITECTURE} REQUIRED)
target_link_libraries(pace_base PUBLIC ${PACE_OPENBLAS_LIBRARY})
