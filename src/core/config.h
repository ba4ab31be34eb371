#pragma once
// Configs are plain structs with defaults; a TOML file overlays them. Each struct reads its
// keys through a ConfigSection, which remembers what was read; finish() turns any key left
// over into an error naming the file and the key, so a typo never silently does nothing.
//
//   ConfigDocument doc = ConfigDocument::from_file("configs/quick.toml");
//   ConfigSection s = doc.section("critic");
//   s.read("epochs", cfg.epochs);            // keeps the default when the key is absent
//   s.read_positive("batch_size", cfg.batch_size);
//   s.finish();                              // unknown key -> pace::Error
//   doc.finish();                            // unknown top-level section -> pace::Error
#include <cstdint>
#include <memory>
#include <set>
#include <string>
#include <vector>

namespace pace {

class ConfigDocument;

class ConfigSection {
 public:
  // Absent keys leave `value` as it is. A key of the wrong type is an error.
  void read(const std::string& key, double& value);
  void read(const std::string& key, float& value);
  void read(const std::string& key, int64_t& value);
  void read(const std::string& key, int& value);
  void read(const std::string& key, bool& value);
  void read(const std::string& key, std::string& value);
  void read(const std::string& key, std::vector<double>& value);
  void read(const std::string& key, std::vector<int64_t>& value);
  void read(const std::string& key, std::vector<std::string>& value);
  // Reads and checks a range; violations are errors naming the key.
  void read_positive(const std::string& key, int& value);
  void read_positive(const std::string& key, double& value);
  void read_in_range(const std::string& key, double& value, double lo, double hi,
                     bool open_lo = false, bool open_hi = false);
  void read_at_least(const std::string& key, int& value, int64_t min);
  void read_at_least(const std::string& key, int64_t& value, int64_t min);
  bool has(const std::string& key) const;
  // A nested table, e.g. section("policy").subsection("encoder").
  ConfigSection subsection(const std::string& key);
  void finish();  // throws on keys that were never read
  std::string path() const { return path_; }
  // A pace::Error naming this section's file and `key` (for checks made outside this class,
  // e.g. an enum read by name).
  [[noreturn]] void fail(const std::string& key, const std::string& message) const;

 private:
  friend class ConfigDocument;
  ConfigSection(std::shared_ptr<void> table, std::string file, std::string path);
  std::shared_ptr<void> table_;  // toml::table, kept opaque so toml++ stays out of headers
  std::string file_;
  std::string path_;
  std::set<std::string> read_keys_;
};

class ConfigDocument {
 public:
  static ConfigDocument from_file(const std::string& path);
  static ConfigDocument from_string(const std::string& text, const std::string& name = "<string>");
  ConfigDocument();  // empty: every read keeps its default
  // A top-level table; an absent one is an empty section.
  ConfigSection section(const std::string& name);
  void finish();  // throws on top-level tables or keys that no section claimed
  const std::string& file() const { return file_; }

 private:
  std::shared_ptr<void> root_;
  std::string file_;
  std::set<std::string> claimed_;
};

}  // namespace pace
