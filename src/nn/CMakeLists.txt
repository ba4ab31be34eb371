target_sources(pace_base PRIVATE
  adamw_kernel.cpp
  lr_schedule.cpp
  observation_layout.cpp
  window_attention_kernel.cpp)
target_sources(pace_learning PRIVATE
  checkpoint.cpp
  compute_kernels.cpp
  data_parallel_shards.cpp
  fused_adamw.cpp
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
