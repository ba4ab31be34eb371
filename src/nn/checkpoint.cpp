#include "nn/checkpoint.h"

#include <filesystem>
#include <set>

#include "core/atomic_file.h"
#include "core/error.h"

namespace pace::nn {

namespace {

constexpr const char* kConfigKey = "pace_config";
// Tensor names get a prefix so they can never collide with the config key.
constexpr const char* kTensorPrefix = "t:";

torch::serialize::InputArchive open_archive(const std::string& path) {
  if (!std::filesystem::exists(path)) throw Error("checkpoint not found", {path, "", ""});
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(path);
  } catch (const std::exception& e) {
    throw Error("not a readable checkpoint (" + std::string(e.what()).substr(0, 120) + ")", {path, "", ""});
  }
  return archive;
}

}  // namespace

void save_checkpoint(const std::string& path, const torch::nn::Module& module, const std::string& config_json) {
  torch::serialize::OutputArchive archive;
  archive.write(kConfigKey, c10::IValue(config_json));
  for (const auto& item : module.named_parameters(true)) archive.write(kTensorPrefix + item.key(), item.value().detach());
  for (const auto& item : module.named_buffers(true)) archive.write(kTensorPrefix + item.key(), item.value().detach(), true);
  AtomicFile file(path);
  try {
    archive.save_to(file.temp_path());
  } catch (const std::exception& e) {
    throw Error("cannot write checkpoint (" + std::string(e.what()).substr(0, 120) + ")", {path, "", ""});
  }
  file.commit();
}

std::string read_checkpoint_config(const std::string& path) {
  torch::serialize::InputArchive archive = open_archive(path);
  c10::IValue value;
  if (!archive.try_read(kConfigKey, value) || !value.isString()) {
    throw Error("checkpoint has no PACE configuration", {path, "", kConfigKey});
  }
  return value.toStringRef();
}

void load_checkpoint_weights(const std::string& path, torch::nn::Module& module) {
  torch::serialize::InputArchive archive = open_archive(path);
  std::set<std::string> stored;
  for (const auto& key : archive.keys()) {
    if (key.rfind(kTensorPrefix, 0) == 0) stored.insert(key.substr(2));
  }
  torch::NoGradGuard no_grad;
  std::set<std::string> expected;
  auto load_one = [&](const std::string& name, torch::Tensor& target, bool is_buffer) {
    expected.insert(name);
    torch::Tensor value;
    if (!archive.try_read(kTensorPrefix + name, value, is_buffer)) {
      throw Error("checkpoint lacks a tensor the model needs", {path, "", name});
    }
    if (value.sizes() != target.sizes()) {
      throw Error("tensor shape " + c10::str(value.sizes()) + " does not match the model's " + c10::str(target.sizes()),
                  {path, "", name});
    }
    target.copy_(value);
  };
  for (auto& item : module.named_parameters(true)) load_one(item.key(), item.value(), false);
  for (auto& item : module.named_buffers(true)) load_one(item.key(), item.value(), true);
  for (const auto& name : stored) {
    if (!expected.count(name)) throw Error("checkpoint holds a tensor the model does not have", {path, "", name});
  }
}

}  // namespace pace::nn
