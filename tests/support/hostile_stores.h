#pragma once
// The stores that crashed or hung libhdf5 (issue 15), rebuilt from tests/data/hostile/:
// original.h5 plus patches.txt, one line per store: "name offset:byte offset:byte ...".
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace pace::testing_support {

inline std::string read_bytes(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

inline void write_bytes(const std::filesystem::path& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
}

// (name, bytes) of every patched store, in the order of patches.txt.
inline std::vector<std::pair<std::string, std::string>> hostile_stores(const std::filesystem::path& dir) {
  const std::string original = read_bytes(dir / "original.h5");
  std::ifstream patches(dir / "patches.txt");
  std::vector<std::pair<std::string, std::string>> out;
  for (std::string line; std::getline(patches, line);) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream fields(line);
    std::string name, patch, bytes = original;
    fields >> name;
    while (fields >> patch) {
      const size_t colon = patch.find(':');
      bytes.at(std::stoul(patch.substr(0, colon))) = static_cast<char>(std::stoi(patch.substr(colon + 1)));
    }
    out.emplace_back(name, std::move(bytes));
  }
  return out;
}

}  // namespace pace::testing_support
