// nn::temporal_encoder_centres (the critic's fused TempEnc for labelling) against LibTorch's
// TransformerEncoder (post-norm, GELU, key padding, eval mode) on the stored windows: the centre
// token's output, for 1, 2 and 3 layers, window radii 1, 3 and 8, widths 16 to 64 in 1 to 8
// heads, feed-forward widths below and above the model's, randomised LayerNorm affines and
// biases (so that each folded bias matters), padding keys, windows in several chunks, out of
// order and not consecutive, more of them than one block, and one window alone. Tolerance, as
// stated in nn/temporal_encoder_kernel.h: within 1e-5 of the values' scale (the largest |value|
// of the reference, at least 1). Also residual_layer_norm against torch::layer_norm, and the
// same bits on a second call.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <vector>

#include "core/error.h"
#include "nn/temporal_encoder_kernel.h"
#include "nn/window_attention_kernel.h"

namespace pace::nn {
namespace {

constexpr double kTolerance = 1e-5;  // of the values' scale

double scaled_error(const torch::Tensor& fast, const torch::Tensor& reference) {
  const double scale = std::max(1.0, reference.abs().max().item<double>());
  return (fast - reference).abs().max().item<double>() / scale;
}

struct Shape {
  int64_t radius, layers, features, heads, feed_forward, chunks, chunk_frames, windows;
};

// A TransformerEncoder with every parameter drawn at random (default init, then the biases and
// the LayerNorm affines perturbed, which LibTorch initialises to 0 and 1).
torch::nn::TransformerEncoder random_encoder(const Shape& s) {
  auto layer = torch::nn::TransformerEncoderLayer(torch::nn::TransformerEncoderLayerOptions(s.features, s.heads)
                                                      .dim_feedforward(s.feed_forward)
                                                      .dropout(0.0)
                                                      .activation(torch::kGELU));
  torch::nn::TransformerEncoder encoder(torch::nn::TransformerEncoderOptions(layer, s.layers));
  torch::NoGradGuard no_grad;
  for (auto& item : encoder->named_parameters()) {
    const std::string& name = item.key();
    torch::Tensor& p = item.value();
    if (name.find("bias") != std::string::npos) p.normal_(0.0, 0.3);
    if (name.find("norm") != std::string::npos && name.find("weight") != std::string::npos) p.uniform_(0.5, 1.5);
  }
  encoder->eval();
  return encoder;
}

std::vector<EncoderLayerWeights> layer_weights(const torch::nn::TransformerEncoder& encoder) {
  std::vector<EncoderLayerWeights> out;
  for (const auto& module : *encoder->layers) {
    auto l = module->as<torch::nn::TransformerEncoderLayerImpl>();
    EncoderLayerWeights w;
    w.in_proj_weight = l->self_attn->in_proj_weight.data_ptr<float>();
    w.in_proj_bias = l->self_attn->in_proj_bias.data_ptr<float>();
    w.out_proj_weight = l->self_attn->out_proj->weight.data_ptr<float>();
    w.out_proj_bias = l->self_attn->out_proj->bias.data_ptr<float>();
    w.linear1_weight = l->linear1->weight.data_ptr<float>();
    w.linear1_bias = l->linear1->bias.data_ptr<float>();
    w.linear2_weight = l->linear2->weight.data_ptr<float>();
    w.linear2_bias = l->linear2->bias.data_ptr<float>();
    w.norm1_weight = l->norm1->weight.data_ptr<float>();
    w.norm1_bias = l->norm1->bias.data_ptr<float>();
    w.norm2_weight = l->norm2->weight.data_ptr<float>();
    w.norm2_bias = l->norm2->bias.data_ptr<float>();
    w.norm1_eps = static_cast<float>(l->norm1->options.eps());
    w.norm2_eps = static_cast<float>(l->norm2->options.eps());
    w.feed_forward = l->linear1->weight.size(0);
    out.push_back(w);
  }
  return out;
}

TEST(TemporalEncoderKernel, CentreOutputsEqualLibTorchsTransformerEncoder) {
  const std::vector<Shape> shapes = {
      {8, 2, 64, 4, 128, 3, 80, 150},  // the default model, a labelling pass's chunk layout, 5 blocks
      {8, 1, 64, 4, 128, 2, 30, 20},  {8, 3, 64, 4, 96, 2, 40, 45}, {3, 2, 32, 2, 64, 4, 12, 33},
      {1, 2, 16, 1, 32, 2, 5, 7},     {3, 3, 48, 8, 160, 1, 20, 1}, {5, 1, 32, 2, 64, 3, 15, 17},
  };
  int case_index = 0;
  for (const Shape& s : shapes) {
    torch::manual_seed(100 + case_index);
    const int64_t W = 2 * s.radius + 1, F = s.features, M = s.windows;
    torch::nn::TransformerEncoder encoder = random_encoder(s);
    // Frames of every chunk with room after them (chunk_stride > chunk_frames F), positions.
    const int64_t stride_frames = s.chunk_frames + 2;
    torch::Tensor storage = torch::randn({s.chunks, stride_frames, F});
    torch::Tensor frames = storage.narrow(1, 0, s.chunk_frames);
    torch::Tensor positions = torch::randn({W, F}) * 0.5;
    // Windows: random chunks and first frames (so neither consecutive nor in order), some runs
    // of consecutive windows too.
    torch::Tensor chunk = torch::randint(0, s.chunks, {M}, torch::kInt64);
    torch::Tensor first = torch::randint(0, s.chunk_frames - W + 1, {M}, torch::kInt64);
    for (int64_t m = 1; m < M; m += 3) {
      if (first[m - 1].item<int64_t>() + 1 <= s.chunk_frames - W) {
        chunk[m] = chunk[m - 1];
        first[m] = first[m - 1] + 1;
      }
    }
    torch::Tensor pad = torch::rand({M, W}) < 0.3;
    pad.select(1, s.radius).fill_(false);

    // The reference: the stored windows through LibTorch's TransformerEncoder.
    torch::NoGradGuard no_grad;
    std::vector<torch::Tensor> windows;
    for (int64_t m = 0; m < M; ++m) {
      windows.push_back(frames[chunk[m].item<int64_t>()].narrow(0, first[m].item<int64_t>(), W) + positions);
    }
    torch::Tensor src = torch::stack(windows);  // [M, W, F]
    torch::Tensor reference = encoder->forward(src.transpose(0, 1), {}, pad).select(0, s.radius);

    TemporalWindows w;
    w.frames = storage.data_ptr<float>();
    w.chunks = s.chunks;
    w.chunk_frames = s.chunk_frames;
    w.chunk_stride = stride_frames * F;
    w.positions = positions.data_ptr<float>();
    w.radius = s.radius;
    w.windows = M;
    w.chunk = chunk.data_ptr<int64_t>();
    w.first = first.data_ptr<int64_t>();
    w.padding = pad.data_ptr<bool>();
    const std::vector<EncoderLayerWeights> layers = layer_weights(encoder);
    torch::Tensor fast = torch::empty({M, F});
    temporal_encoder_centres(w, layers, {F, s.heads}, fast.data_ptr<float>());
    EXPECT_LE(scaled_error(fast, reference), kTolerance)
        << "case " << case_index << ": r " << s.radius << ", " << s.layers << " layers, F " << F << ", H " << s.heads;
    torch::Tensor again = torch::empty({M, F});
    temporal_encoder_centres(w, layers, {F, s.heads}, again.data_ptr<float>());
    EXPECT_TRUE(torch::equal(fast, again)) << "case " << case_index;
    ++case_index;
  }
}

TEST(TemporalEncoderKernel, ResidualLayerNormEqualsLibTorch) {
  torch::manual_seed(3);
  for (int64_t F : {5, 16, 64, 67}) {
    const int64_t rows = 9;
    torch::Tensor a = torch::randn({rows, F}) * 3.0, b = torch::randn({rows, F}), z = torch::randn({rows, F});
    torch::Tensor bias = torch::randn({F}), gamma = torch::rand({F}) + 0.5, beta = torch::randn({F});
    torch::Tensor reference = torch::layer_norm((a + b) + (z + bias), {F}, gamma, beta, 1e-5);
    torch::Tensor fast = z.clone();
    residual_layer_norm(a.data_ptr<float>(), F, b.data_ptr<float>(), F, fast.data_ptr<float>(), F, rows, F,
                        bias.data_ptr<float>(), gamma.data_ptr<float>(), beta.data_ptr<float>(), 1e-5f);
    EXPECT_LE(scaled_error(fast, reference), kTolerance) << "F " << F;
    // Without the second residual and the bias.
    reference = torch::layer_norm(a + z, {F}, gamma, beta, 1e-5);
    fast = z.clone();
    residual_layer_norm(a.data_ptr<float>(), F, nullptr, 0, fast.data_ptr<float>(), F, rows, F, nullptr,
                        gamma.data_ptr<float>(), beta.data_ptr<float>(), 1e-5f);
    EXPECT_LE(scaled_error(fast, reference), kTolerance) << "F " << F;
  }
}

// The fused path's build of the attention kernel against the reference build: within the
// tolerance, and NaN where every key is padding, as the reference (and LibTorch) give.
TEST(TemporalEncoderKernel, NativeAttentionEqualsTheReferenceKernel) {
  torch::manual_seed(9);
  for (int64_t d : {8, 16, 32, 6}) {
    for (int64_t Q : {17, 1}) {
      const int64_t N = 11, W = 17, H = 3, F = H * d;
      torch::Tensor q = torch::randn({N, Q, F}), k = torch::randn({N, W, F}), v = torch::randn({N, W, F});
      torch::Tensor pad = torch::rand({N, W}) < 0.3;
      pad[4].fill_(true);  // a window of padding only
      const WindowAttentionShape shape{N, Q, W, H, d};
      torch::Tensor reference = torch::empty({N, Q, F}), fast = torch::empty({N, Q, F});
      auto tokens = [](const torch::Tensor& t) { return TokenArray{t.data_ptr<float>(), t.stride(0), t.stride(1)}; };
      window_attention_forward(tokens(q), tokens(k), tokens(v), pad.data_ptr<bool>(), shape, nullptr,
                               reference.data_ptr<float>());
      window_attention_forward_native(tokens(q), tokens(k), tokens(v), pad.data_ptr<bool>(), shape, nullptr,
                                      fast.data_ptr<float>());
      EXPECT_TRUE(fast[4].isnan().all().item<bool>()) << "d " << d << ", Q " << Q;
      torch::Tensor rest = torch::cat({torch::arange(0, 4), torch::arange(5, N)});
      EXPECT_LE(scaled_error(fast.index_select(0, rest), reference.index_select(0, rest)), kTolerance)
          << "d " << d << ", Q " << Q;
    }
  }
}

TEST(TemporalEncoderKernel, InconsistentWindowsAreErrors) {
  const Shape s{2, 1, 16, 2, 32, 1, 8, 1};
  torch::manual_seed(0);
  torch::nn::TransformerEncoder encoder = random_encoder(s);
  const std::vector<EncoderLayerWeights> layers = layer_weights(encoder);
  torch::Tensor frames = torch::randn({1, 8, 16}), positions = torch::randn({5, 16}), out = torch::empty({1, 16});
  torch::Tensor chunk = torch::zeros({1}, torch::kInt64), first = torch::full({1}, 4, torch::kInt64);
  torch::Tensor pad = torch::zeros({1, 5}, torch::kBool);
  TemporalWindows w{frames.data_ptr<float>(),
                    1,
                    8,
                    8 * 16,
                    positions.data_ptr<float>(),
                    2,
                    1,
                    chunk.data_ptr<int64_t>(),
                    first.data_ptr<int64_t>(),
                    pad.data_ptr<bool>()};
  EXPECT_THROW(temporal_encoder_centres(w, layers, {16, 2}, out.data_ptr<float>()), Error);  // frames 4 .. 8 of 8
  first.fill_(3);
  EXPECT_NO_THROW(temporal_encoder_centres(w, layers, {16, 2}, out.data_ptr<float>()));
  pad[0][2] = true;  // the centre
  EXPECT_THROW(temporal_encoder_centres(w, layers, {16, 2}, out.data_ptr<float>()), Error);
  pad[0][2] = false;
  EXPECT_THROW(temporal_encoder_centres(w, layers, {16, 3}, out.data_ptr<float>()), Error);  // 3 heads of 16
  EXPECT_THROW(temporal_encoder_centres(w, {}, {16, 2}, out.data_ptr<float>()), Error);
}

}  // namespace
}  // namespace pace::nn
