#pragma once
// The mean embedding of an instruction's words, [N, L] word ids (0 = padding) -> [N, D], as one
// autograd operator: out_n = sum_{l: id_nl > 0} table[id_nl] / max(#{l: id_nl > 0}, 1).
// Why: the same mean through LibTorch's operators (the looked-up [N, L, D] words times a
// presence mask, a sum over L and a division: nn::ObservationEncoder's reference path) forms
// and passes over [N, L, D] tensors three times forward and three times back, 3.6% of a
// policy training step at the default sizes (bench_policy with and without the instruction);
// here only the present words are read, and the backward adds each row's gradient / count into
// the present words' table rows, in row and word order.
//
// Values: the same words summed in the reference's order, then divided by the count: bit for
// bit for embeddings 8 or 16 wide (the shipped 16) up to 16 words (the shipped max_words),
// within a float sum's rounding otherwise (tests/nn/test_mean_word_embedding.cpp). The table
// gradient: each present word's g_n / count added in row and word order, the additions
// nn::gather_rows' backward made for the same rows (the padding words' zeros went to row 0);
// within a float sum's rounding of Embedding's (tested).
// Learning code only (includes LibTorch).
#include <torch/torch.h>

namespace pace::nn {

// table [V, D] float CPU, ids [N, L] int64 in [0, V) -> [N, D]. The gradient flows to table if
// it requires one; none to ids. No second derivative (a backward with create_graph is a
// pace::Error).
torch::Tensor mean_word_embedding(const torch::Tensor& table, const torch::Tensor& ids);

// The operator's two passes on raw arrays, also the policy's graph-free step's
// (policy/graph_free_objective.h). Forward: table [V, D], ids [N, L] -> out [N, D] (row stride
// ld_out), a pace::Error for an id outside [0, V). Backward: each present word's
// grad [N, D] (row stride ld_grad) / count added into grad_table's rows (not zeroed here).
void mean_word_embedding_forward(const float* table, int64_t V, int64_t D, const int64_t* ids, int64_t N, int64_t L,
                                 float* out, int64_t ld_out);
void mean_word_embedding_add_gradient(const float* grad, int64_t ld_grad, const int64_t* ids, int64_t N, int64_t L,
                                      int64_t D, float* grad_table);

}  // namespace pace::nn
