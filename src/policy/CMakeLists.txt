# Torch-free parts (configuration, router) build with the fast library; the flow policy,
# objectives, chunks and the checkpointed Policy with LibTorch.
target_sources(pace_base PRIVATE
  flow_matching_kernel.cpp
  policy_config.cpp
  router.cpp)
target_sources(pace_learning PRIVATE
  flow_policy.cpp
  graph_free_objective.cpp
  objectives.cpp
  policy.cpp
  policy_chunks.cpp
  sharded_objective.cpp)
