#include "nn/weight_average.h"

#include <algorithm>

namespace pace::nn {

WeightAverage::WeightAverage(std::vector<torch::Tensor> parameters, double decay)
    : parameters_(std::move(parameters)), decay_(decay) {
  if (!enabled()) return;
  torch::NoGradGuard no_grad;
  shadow_.reserve(parameters_.size());
  for (const auto& p : parameters_) shadow_.push_back(p.detach().clone());
}

void WeightAverage::update() {
  if (!enabled()) return;
  ++updates_;
  const double ramp = static_cast<double>(1 + updates_) / static_cast<double>(10 + updates_);
  const double d = std::min(decay_, ramp);
  torch::NoGradGuard no_grad;
  for (size_t i = 0; i < parameters_.size(); ++i) shadow_[i].mul_(d).add_(parameters_[i].detach(), 1.0 - d);
}

void WeightAverage::copy_to_parameters() {
  if (!enabled()) return;
  torch::NoGradGuard no_grad;
  for (size_t i = 0; i < parameters_.size(); ++i) parameters_[i].copy_(shadow_[i]);
}

}  // namespace pace::nn
