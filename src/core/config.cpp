#include "core/config.h"

#include <toml++/toml.h>

#include <cmath>
#include <limits>

#include "core/error.h"

namespace pace {

namespace {
toml::table& as_table(const std::shared_ptr<void>& p) { return *static_cast<toml::table*>(p.get()); }
std::string join(const std::string& path, const std::string& key) { return path.empty() ? key : path + "." + key; }
}  // namespace

ConfigSection::ConfigSection(std::shared_ptr<void> table, std::string file, std::string path)
    : table_(std::move(table)), file_(std::move(file)), path_(std::move(path)) {}

void ConfigSection::fail(const std::string& key, const std::string& message) const {
  throw Error(message, {file_, "", join(path_, key)});
}

bool ConfigSection::has(const std::string& key) const { return as_table(table_).contains(key); }

void ConfigSection::read(const std::string& key, double& value) {
  read_keys_.insert(key);
  const toml::node* node = as_table(table_).get(key);
  if (!node) return;
  if (auto v = node->value<double>()) {
    value = *v;  // toml++ converts integers to double here
  } else {
    fail(key, "expected a number");
  }
}

void ConfigSection::read(const std::string& key, float& value) {
  double v = value;
  read(key, v);
  value = static_cast<float>(v);
}

void ConfigSection::read(const std::string& key, int64_t& value) {
  read_keys_.insert(key);
  const toml::node* node = as_table(table_).get(key);
  if (!node) return;
  if (!node->is_integer()) fail(key, "expected an integer");
  value = node->as_integer()->get();
}

void ConfigSection::read(const std::string& key, int& value) {
  int64_t v = value;
  read(key, v);
  // A cast would wrap 4294967297 to 1 and pass every later range check.
  if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max()) fail(key, "integer out of range");
  value = static_cast<int>(v);
}

void ConfigSection::read(const std::string& key, bool& value) {
  read_keys_.insert(key);
  const toml::node* node = as_table(table_).get(key);
  if (!node) return;
  if (!node->is_boolean()) fail(key, "expected true or false");
  value = node->as_boolean()->get();
}

void ConfigSection::read(const std::string& key, std::string& value) {
  read_keys_.insert(key);
  const toml::node* node = as_table(table_).get(key);
  if (!node) return;
  if (!node->is_string()) fail(key, "expected a string");
  value = node->as_string()->get();
}

void ConfigSection::read(const std::string& key, std::vector<double>& value) {
  read_keys_.insert(key);
  const toml::node* node = as_table(table_).get(key);
  if (!node) return;
  const toml::array* array = node->as_array();
  if (!array) fail(key, "expected an array of numbers");
  std::vector<double> out;
  for (const auto& element : *array) {
    auto v = element.value<double>();
    if (!v) fail(key, "expected an array of numbers");
    out.push_back(*v);
  }
  value = std::move(out);
}

void ConfigSection::read(const std::string& key, std::vector<int64_t>& value) {
  read_keys_.insert(key);
  const toml::node* node = as_table(table_).get(key);
  if (!node) return;
  const toml::array* array = node->as_array();
  if (!array) fail(key, "expected an array of integers");
  std::vector<int64_t> out;
  for (const auto& element : *array) {
    if (!element.is_integer()) fail(key, "expected an array of integers");
    out.push_back(element.as_integer()->get());
  }
  value = std::move(out);
}

void ConfigSection::read(const std::string& key, std::vector<std::string>& value) {
  read_keys_.insert(key);
  const toml::node* node = as_table(table_).get(key);
  if (!node) return;
  const toml::array* array = node->as_array();
  if (!array) fail(key, "expected an array of strings");
  std::vector<std::string> out;
  for (const auto& element : *array) {
    if (!element.is_string()) fail(key, "expected an array of strings");
    out.push_back(element.as_string()->get());
  }
  value = std::move(out);
}

void ConfigSection::read_positive(const std::string& key, int& value) {
  read(key, value);
  if (value <= 0) fail(key, "must be positive, got " + std::to_string(value));
}

void ConfigSection::read_positive(const std::string& key, double& value) {
  read(key, value);
  if (!(value > 0) || !std::isfinite(value)) fail(key, "must be a positive number");
}

void ConfigSection::read_in_range(const std::string& key, double& value, double lo, double hi, bool open_lo,
                                  bool open_hi) {
  read(key, value);
  bool ok = std::isfinite(value) && (open_lo ? value > lo : value >= lo) && (open_hi ? value < hi : value <= hi);
  if (!ok) {
    fail(key, "must be in " + std::string(open_lo ? "(" : "[") + std::to_string(lo) + ", " + std::to_string(hi) +
                  (open_hi ? ")" : "]") + ", got " + std::to_string(value));
  }
}

void ConfigSection::read_at_least(const std::string& key, int& value, int64_t min) {
  read(key, value);
  if (value < min) fail(key, "must be at least " + std::to_string(min) + ", got " + std::to_string(value));
}

void ConfigSection::read_at_least(const std::string& key, int64_t& value, int64_t min) {
  read(key, value);
  if (value < min) fail(key, "must be at least " + std::to_string(min) + ", got " + std::to_string(value));
}

ConfigSection ConfigSection::subsection(const std::string& key) {
  read_keys_.insert(key);
  toml::table& table = as_table(table_);
  toml::node* node = table.get(key);
  if (node && !node->is_table()) fail(key, "expected a table");
  if (!node) {
    return ConfigSection(std::make_shared<toml::table>(), file_, join(path_, key));
  }
  // Alias the nested table, keeping the document alive through the shared owner.
  std::shared_ptr<void> nested(table_, node->as_table());
  return ConfigSection(nested, file_, join(path_, key));
}

void ConfigSection::finish() {
  for (const auto& [key, node] : as_table(table_)) {
    std::string name(key.str());
    if (!read_keys_.count(name)) fail(name, "unknown config key");
  }
}

ConfigDocument::ConfigDocument() : root_(std::make_shared<toml::table>()) {}

ConfigDocument ConfigDocument::from_file(const std::string& path) {
  ConfigDocument doc;
  doc.file_ = path;
  try {
    doc.root_ = std::make_shared<toml::table>(toml::parse_file(path));
  } catch (const toml::parse_error& e) {
    std::string message = std::string(e.description());
    auto line = e.source().begin.line;
    throw Error("invalid TOML at line " + std::to_string(line) + ": " + message, {path, "", ""});
  }
  return doc;
}

ConfigDocument ConfigDocument::from_string(const std::string& text, const std::string& name) {
  ConfigDocument doc;
  doc.file_ = name;
  try {
    doc.root_ = std::make_shared<toml::table>(toml::parse(text, name));
  } catch (const toml::parse_error& e) {
    throw Error("invalid TOML: " + std::string(e.description()), {name, "", ""});
  }
  return doc;
}

ConfigSection ConfigDocument::section(const std::string& name) {
  claimed_.insert(name);
  toml::table& table = as_table(root_);
  toml::node* node = table.get(name);
  if (node && !node->is_table()) throw Error("expected a table", {file_, "", name});
  if (!node) return ConfigSection(std::make_shared<toml::table>(), file_, name);
  std::shared_ptr<void> nested(root_, node->as_table());
  return ConfigSection(nested, file_, name);
}

void ConfigDocument::finish() {
  for (const auto& [key, node] : as_table(root_)) {
    std::string name(key.str());
    if (!claimed_.count(name)) throw Error("unknown config section or key", {file_, "", name});
  }
}

}  // namespace pace
