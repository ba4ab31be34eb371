#pragma once
// An exponential moving average of parameters, the weights a flow policy is sampled with in
// openpi (ema_decay 0.99) and Diffusion Policy: the last iterate of a few thousand AdamW steps
// on a few dozen episodes moves with every batch, the average much less (docs/experiments.md:
// three training seeds of the same SFT continuation scored 52-69% SR without it). The
// effective decay ramps up as min(decay, (1 + n) / (10 + n)) after n updates, so that a short
// run is not an average dominated by its starting point. Learning code only (LibTorch).
#include <torch/torch.h>

#include <vector>

namespace pace::nn {

class WeightAverage {
 public:
  // decay 0 turns the average off: update() does nothing and copy_to_parameters() leaves the
  // last iterate in place.
  WeightAverage(std::vector<torch::Tensor> parameters, double decay);

  // After each optimiser step: shadow = d * shadow + (1 - d) * parameter.
  void update();
  // Writes the average into the parameters (at the end of training).
  void copy_to_parameters();
  bool enabled() const { return decay_ > 0.0; }

 private:
  std::vector<torch::Tensor> parameters_;
  std::vector<torch::Tensor> shadow_;
  double decay_;
  int64_t updates_ = 0;
};

}  // namespace pace::nn
