#pragma once
// Precompiled for every translation unit of pace_learning (see CMakeLists.txt).
#include <torch/torch.h>
