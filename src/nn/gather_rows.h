#pragma once
// rows = table.index_select(0, index) as one autograd operator whose backward is one native
// pass: each row of the incoming gradient added to its table row, in index order. Why:
// LibTorch 1.13's index_select backward (index_add_ on a 2-D tensor) runs one add operator per
// index, and Embedding's backward (embedding_dense_backward) several passes; the fused policy
// path looks up thousands of rows per training step (the instruction's words, the conditions,
// the terms' features), which took ~3.5% of a step that way (perf, bench_policy).
//
// The same values as index_select; the same gradient up to the order of each table row's sum
// (here in index order), the same bits every time. Tested in tests/nn/test_gather_rows.cpp.
// Learning code only (includes LibTorch).
#include <torch/torch.h>

namespace pace::nn {

// table [R, C] float CPU, index [N] int64 in [0, R) -> [N, C]. The gradient flows to table if
// it requires one; none to index. No second derivative (a backward with create_graph is a
// pace::Error).
torch::Tensor gather_rows(const torch::Tensor& table, const torch::Tensor& index);

// The backward's pass, also the policy's graph-free step's (policy/graph_free_objective.h):
// table row index[i] += grad row i, for i in order; grad [n, cols], table [R, cols] contiguous.
void add_rows_at(const float* grad, const int64_t* index, int64_t n, int64_t cols, float* table);

}  // namespace pace::nn
