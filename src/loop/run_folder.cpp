// The run folder's layout: see run_folder.h.
#include "loop/run_folder.h"

#include <algorithm>
#include <filesystem>

#include "core/atomic_file.h"
#include "core/error.h"

namespace fs = std::filesystem;

namespace pace::loop {

namespace {

// Numbers N of the sub-folders <prefix>N of `dir` (for which `keep` holds), ascending.
template <class Keep>
std::vector<int64_t> numbered_dirs(const fs::path& dir, const std::string& prefix, Keep keep) {
  std::vector<int64_t> out;
  if (!fs::is_directory(dir)) return out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (!e.is_directory() || n.rfind(prefix, 0) != 0 || !keep(e.path())) continue;
    try {
      out.push_back(std::stoll(n.substr(prefix.size())));
    } catch (const std::exception&) {
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

bool prepare_run_folder(const std::string& dir, const std::string& text, const std::string& hash, bool resume,
                        const std::string& verb) {
  const std::string stored_config = (fs::path(dir) / "config.toml").string();
  const std::string stored_hash = (fs::path(dir) / "config.hash").string();
  if (fs::exists(stored_hash)) {
    std::string old = read_text_file(stored_hash);
    while (!old.empty() && (old.back() == '\n' || old.back() == ' ')) old.pop_back();
    if (!resume) {
      throw Error("the run folder already holds a run; pass --resume to continue it, or choose another --out",
                  {dir, "", "--out"});
    }
    if (old != hash) {
      throw Error("the run folder was made from another config (hash " + old + ", this config " + hash + ")",
                  {stored_config, "", "--resume"});
    }
    return true;
  }
  if (fs::exists(dir) && !fs::is_empty(dir)) {
    throw Error("the folder exists and is not a run folder of " + verb + "; choose another --out", {dir, "", "--out"});
  }
  fs::create_directories(dir);
  write_text_file_atomically(stored_config, text);
  write_text_file_atomically(stored_hash, hash + "\n");  // written last: the folder is a run now
  return false;
}

std::string seed_dir_name(int64_t seed) { return "seed_" + std::to_string(seed); }

std::string pretrain_dir(const std::string& run_dir) { return (fs::path(run_dir) / "shared" / "pretrain").string(); }
std::string pretrain_corpus_path(const std::string& run_dir) {
  return (fs::path(pretrain_dir(run_dir)) / "corpus.h5").string();
}
std::string pretrain_policy_path(const std::string& run_dir) {
  return (fs::path(pretrain_dir(run_dir)) / kPolicyFile).string();
}
std::string pretrain_summary_path(const std::string& run_dir) {
  return (fs::path(pretrain_dir(run_dir)) / "pretrain.json").string();
}
std::string encoder_corpus_path(const std::string& run_dir) {
  return (fs::path(pretrain_dir(run_dir)) / "encoder_corpus.h5").string();
}
std::string encoder_path(const std::string& run_dir) {
  return (fs::path(pretrain_dir(run_dir)) / "visual_encoder.pt").string();
}
std::string encoder_summary_path(const std::string& run_dir) {
  return (fs::path(pretrain_dir(run_dir)) / "visual_encoder.json").string();
}

std::string shared_round0_dir(const std::string& run_dir, int64_t seed) {
  return (fs::path(run_dir) / "shared" / seed_dir_name(seed) / "round_0").string();
}

std::string shared_delta1_path(const std::string& run_dir, int64_t seed) {
  return round_file(shared_round0_dir(run_dir, seed), "delta_1.h5");
}

std::string method_round_dir(const std::string& run_dir, const std::string& method, int64_t seed, int round) {
  if (round == 0) return shared_round0_dir(run_dir, seed);
  return (fs::path(run_dir) / method / seed_dir_name(seed) / ("round_" + std::to_string(round))).string();
}

std::string curriculum_dir(const std::string& round_dir, const std::string& objective) {
  return (fs::path(round_dir) / ("curriculum_" + objective)).string();
}

std::string round_file(const std::string& round_dir, const std::string& file) {
  return (fs::path(round_dir) / file).string();
}

std::string videos_dir(const std::string& round_dir) { return (fs::path(round_dir) / "videos").string(); }

std::string videos_index_path(const std::string& round_dir) {
  return (fs::path(videos_dir(round_dir)) / "videos.json").string();
}

std::vector<int64_t> shared_seeds(const std::string& run_dir) {
  return numbered_dirs(fs::path(run_dir) / "shared", "seed_", [](const fs::path&) { return true; });
}

std::vector<int64_t> method_seeds(const std::string& run_dir, const std::string& method) {
  return numbered_dirs(fs::path(run_dir) / method, "seed_", [](const fs::path&) { return true; });
}

std::vector<int> method_rounds_with(const std::string& run_dir, const std::string& method, int64_t seed,
                                    const std::string& file) {
  std::vector<int> out;
  for (int64_t r : numbered_dirs(fs::path(run_dir) / method / seed_dir_name(seed), "round_",
                                 [&](const fs::path& p) { return fs::exists(p / file); })) {
    out.push_back(static_cast<int>(r));
  }
  return out;
}

}  // namespace pace::loop
