#include "loop/machine_record.h"

#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace pace::loop {

std::string machine_record_path(const std::string& run_dir) { return (fs::path(run_dir) / "machine.json").string(); }

std::vector<ComputeKernels> read_machine_record(const std::string& run_dir) {
  const std::string path = machine_record_path(run_dir);
  std::vector<ComputeKernels> out;
  if (!fs::exists(path)) return out;
  try {
    const json j = json::parse(read_text_file(path));
    const json& list = j.at("starts");
    if (!list.is_array()) throw Error("not a machine record: \"starts\" is not a list", {path, "", ""});
    for (const json& s : list) {
      out.push_back({s.at("cpu").get<std::string>(), s.at("torch_kernels").get<std::string>(),
                     s.at("blas_core").get<std::string>()});
    }
  } catch (const json::exception& e) {
    throw Error(std::string("not a machine record: ") + e.what(), {path, "", ""});
  }
  return out;
}

bool same_kernels(const ComputeKernels& a, const ComputeKernels& b) {
  return a.torch_kernels == b.torch_kernels && a.blas_core == b.blas_core;
}

bool add_to_machine_record(const std::string& run_dir, const ComputeKernels& kernels, bool resumed) {
  std::vector<ComputeKernels> starts = read_machine_record(run_dir);
  if (starts.empty() && resumed) starts.push_back({"unknown", "unknown", "unknown"});
  const bool changed = !starts.empty() && !same_kernels(starts.back(), kernels);
  if (!starts.empty() && starts.back() == kernels) return false;
  starts.push_back(kernels);
  json list = json::array();
  for (const auto& s : starts) {
    list.push_back({{"cpu", s.cpu}, {"torch_kernels", s.torch_kernels}, {"blas_core", s.blas_core}});
  }
  write_text_file_atomically(machine_record_path(run_dir), json{{"starts", list}}.dump(2) + "\n");
  return changed;
}

}  // namespace pace::loop
