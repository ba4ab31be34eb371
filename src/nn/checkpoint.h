#pragma once
// Self-describing checkpoints: one file (torch::serialize archive) holding every parameter
// and buffer of a module under its dotted name, plus a JSON string "pace_config" that says
// how to rebuild the module (kind, sizes, data layout). Readers rebuild from the JSON, then
// load the weights; any missing tensor or differing shape is a pace::Error naming the
// file and the tensor. Written through AtomicFile: a crash never leaves a half checkpoint.
#include <torch/torch.h>

#include <string>

namespace pace::nn {

void save_checkpoint(const std::string& path, const torch::nn::Module& module, const std::string& config_json);
// The JSON stored by save_checkpoint; pace::Error if the file is missing or not ours.
std::string read_checkpoint_config(const std::string& path);
// Copies the stored tensors into `module`; names and shapes must match exactly, both ways.
void load_checkpoint_weights(const std::string& path, torch::nn::Module& module);

}  // namespace pace::nn
