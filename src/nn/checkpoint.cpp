#include "nn/checkpoint.h"

#include <filesystem>
#include <fstream>
#include <sstream>
#include <map>
#include <set>

#include "core/atomic_file.h"
#include "core/error.h"

namespace pace::nn {

namespace {

constexpr const char* kConfigKey = "pace_config";
// Tensor names get a prefix so they can never collide with the config key.
constexpr const char* kTensorPrefix = "t:";
// LibTorch's archive checks no checksum: a checkpoint with changed bytes in its weights
// loads and runs. So save_checkpoint stores a digest of the configuration and of every
// tensor (name, dtype, shape, bytes) and the readers recompute it. Checkpoints written
// before the digest existed have none and are read as before.
constexpr const char* kDigestKey = "pace_digest";

// FNV-1a, 64 bits: not cryptographic; it finds accidental corruption, which is its job here.
class Digest {
 public:
  void add(const void* data, size_t size) {
    const auto* bytes = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < size; ++i) hash_ = (hash_ ^ bytes[i]) * 1099511628211ull;
  }
  void add(const std::string& s) {
    const uint64_t n = s.size();
    add(&n, sizeof n);
    add(s.data(), s.size());
  }
  void add(const std::string& name, const torch::Tensor& tensor) {
    add(name);
    add(std::string(c10::toString(tensor.scalar_type())));
    for (int64_t d : tensor.sizes()) add(&d, sizeof d);
    torch::Tensor flat = tensor.detach().to(torch::kCPU).contiguous();
    add(flat.data_ptr(), flat.numel() * flat.element_size());
  }
  int64_t value() const { return static_cast<int64_t>(hash_); }

 private:
  uint64_t hash_ = 14695981039346656037ull;
};

// The digest of a checkpoint: its configuration, then its tensors in name order.
int64_t checkpoint_digest(const std::string& config_json, const std::map<std::string, torch::Tensor>& tensors) {
  Digest digest;
  digest.add(config_json);
  for (const auto& [name, tensor] : tensors) digest.add(name, tensor);
  return digest.value();
}

// LibTorch's messages run over several lines (a C++ backtrace); an error is one line.
std::string first_line(const char* what) {
  std::string text(what);
  text = text.substr(0, text.find('\n'));
  return text.size() > 120 ? text.substr(0, 120) + "..." : text;
}

torch::serialize::InputArchive open_archive(const std::string& path) {
  if (!std::filesystem::exists(path)) throw Error("checkpoint not found", {path, "", ""});
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(path);
  } catch (const std::exception& e) {
    throw Error("not a readable checkpoint (" + first_line(e.what()) + ")", {path, "", ""});
  }
  return archive;
}

// Every stored tensor by name; when the checkpoint has a digest, a mismatch is an error.
std::map<std::string, torch::Tensor> read_checked_tensors(torch::serialize::InputArchive& archive,
                                                          const std::string& path, const std::string& config_json) {
  std::map<std::string, torch::Tensor> tensors;
  std::vector<std::string> keys;
  try {
    keys = archive.keys();
  } catch (const std::exception& e) {
    throw Error("not a readable checkpoint (" + first_line(e.what()) + ")", {path, "", ""});
  }
  for (const auto& key : keys) {
    if (key.rfind(kTensorPrefix, 0) != 0) continue;
    torch::Tensor value;
    bool read = false;
    try {
      read = archive.try_read(key, value);
    } catch (const std::exception& e) {
      throw Error("cannot read tensor (" + first_line(e.what()) + ")", {path, "", key.substr(2)});
    }
    if (!read) throw Error("cannot read tensor", {path, "", key.substr(2)});
    tensors[key.substr(2)] = value;
  }
  c10::IValue stored;
  bool has_digest = false;
  try {
    has_digest = archive.try_read(kDigestKey, stored);
  } catch (const std::exception&) {
    has_digest = false;
  }
  if (has_digest) {
    if (!stored.isInt() || stored.toInt() != checkpoint_digest(config_json, tensors)) {
      throw Error("checksum mismatch: the checkpoint changed after it was written (corrupt file)", {path, "", ""});
    }
  }
  return tensors;
}

}  // namespace

void save_checkpoint(const std::string& path, const torch::nn::Module& module, const std::string& config_json) {
  torch::serialize::OutputArchive archive;
  archive.write(kConfigKey, c10::IValue(config_json));
  std::map<std::string, torch::Tensor> tensors;
  for (const auto& item : module.named_parameters(true)) {
    archive.write(kTensorPrefix + item.key(), item.value().detach());
    tensors[item.key()] = item.value();
  }
  for (const auto& item : module.named_buffers(true)) {
    archive.write(kTensorPrefix + item.key(), item.value().detach(), true);
    tensors[item.key()] = item.value();
  }
  archive.write(kDigestKey, c10::IValue(checkpoint_digest(config_json, tensors)));
  AtomicFile file(path);
  // Serialised in memory, then written by us: LibTorch's file writer throws from its
  // destructor when the disk is full, which ends the program (std::terminate).
  std::ostringstream bytes;
  try {
    archive.save_to(bytes);
  } catch (const std::exception& e) {
    throw Error("cannot write checkpoint (" + first_line(e.what()) + ")", {path, "", ""});
  }
  file.write_all(bytes.str(), "the checkpoint");
  file.commit();
}

std::string read_checkpoint_config(const std::string& path) {
  torch::serialize::InputArchive archive = open_archive(path);
  c10::IValue value;
  if (!archive.try_read(kConfigKey, value) || !value.isString()) {
    throw Error("checkpoint has no PACE configuration", {path, "", kConfigKey});
  }
  // The configuration is checked with the weights, before anything is built from it.
  std::string config = value.toStringRef();
  read_checked_tensors(archive, path, config);
  return config;
}

void load_checkpoint_weights(const std::string& path, torch::nn::Module& module) {
  torch::serialize::InputArchive archive = open_archive(path);
  c10::IValue config;
  if (!archive.try_read(kConfigKey, config) || !config.isString()) {
    throw Error("checkpoint has no PACE configuration", {path, "", kConfigKey});
  }
  const std::map<std::string, torch::Tensor> stored = read_checked_tensors(archive, path, config.toStringRef());
  torch::NoGradGuard no_grad;
  std::set<std::string> expected;
  auto load_one = [&](const std::string& name, torch::Tensor& target, bool) {
    expected.insert(name);
    auto it = stored.find(name);
    if (it == stored.end()) throw Error("checkpoint lacks a tensor the model needs", {path, "", name});
    const torch::Tensor& value = it->second;
    if (value.scalar_type() != target.scalar_type()) {
      throw Error(std::string("tensor of type ") + c10::toString(value.scalar_type()) + " where the model has " +
                      c10::toString(target.scalar_type()),
                  {path, "", name});
    }
    if (value.sizes() != target.sizes()) {
      throw Error("tensor shape " + c10::str(value.sizes()) + " does not match the model's " + c10::str(target.sizes()),
                  {path, "", name});
    }
    target.copy_(value);
  };
  for (auto& item : module.named_parameters(true)) load_one(item.key(), item.value(), false);
  for (auto& item : module.named_buffers(true)) load_one(item.key(), item.value(), true);
  for (const auto& [name, tensor] : stored) {
    if (!expected.count(name)) throw Error("checkpoint holds a tensor the model does not have", {path, "", name});
  }
}

}  // namespace pace::nn
