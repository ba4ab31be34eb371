#pragma once
// Plain values packed into bytes for the byte collectives (ProcessGroup::broadcast_bytes,
// all_gather_bytes): lengths and raw values, so doubles and NaNs pass exactly. For records
// exchanged between ranks of one build on one kind of machine (no byte-order conversion).
// Torch-free, header-only.
//
//   PackedBytes out;  out.text(name);  out.values(costs);
//   UnpackedBytes in(out.bytes());  std::string name = in.text();  auto costs = in.values<double>();
//
// A record sent whole lists its fields once, in a generic lambda that serves both directions:
//
//   const auto fields = [](auto& v, auto& r) { v(r.name); v(r.costs); };
//   pack_record(out, record, fields);   Record r = unpack_record<Record>(in, fields);
#include <cstdint>
#include <cstring>
#include <map>
#include <string>
#include <type_traits>
#include <vector>

#include "core/error.h"

namespace pace::dist {

class PackedBytes {
 public:
  void count(uint64_t n) { bytes_.append(reinterpret_cast<const char*>(&n), sizeof n); }
  void number(int64_t v) { bytes_.append(reinterpret_cast<const char*>(&v), sizeof v); }
  void text(const std::string& s) {
    count(s.size());
    bytes_ += s;
  }
  template <class T>
  void values(const std::vector<T>& v) {
    count(v.size());
    bytes_.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
  }
  const std::string& bytes() const { return bytes_; }

 private:
  std::string bytes_;
};

// Reads what PackedBytes wrote, in the same order; bytes cut short are a pace::Error naming `what`.
class UnpackedBytes {
 public:
  UnpackedBytes(const std::string& bytes, std::string what) : bytes_(bytes), what_(std::move(what)) {}
  bool done() const { return at_ == bytes_.size(); }
  uint64_t count() {
    uint64_t n = 0;
    take(&n, sizeof n);
    return n;
  }
  int64_t number() {
    int64_t v = 0;
    take(&v, sizeof v);
    return v;
  }
  std::string text() {
    std::string s(checked_size(count(), 1), '\0');
    take(s.data(), s.size());
    return s;
  }
  template <class T>
  std::vector<T> values() {
    std::vector<T> v(checked_size(count(), sizeof(T)));
    take(v.data(), v.size() * sizeof(T));
    return v;
  }

 private:
  size_t checked_size(uint64_t n, size_t item) const {
    if (n > (bytes_.size() - at_) / item) throw Error(what_ + " arrived cut short");
    return static_cast<size_t>(n);
  }
  void take(void* out, size_t n) {
    if (n > bytes_.size() - at_) throw Error(what_ + " arrived cut short");
    if (n > 0) std::memcpy(out, bytes_.data() + at_, n);
    at_ += n;
  }
  const std::string& bytes_;
  std::string what_;
  size_t at_ = 0;
};

// The visitors packed_fields is called with: a field is a string, an integer (as a number),
// a vector of plain values, or a map of strings to such vectors.
class PackWriter {
 public:
  explicit PackWriter(PackedBytes& out) : out_(out) {}
  void operator()(const std::string& s) { out_.text(s); }
  template <class T, std::enable_if_t<std::is_integral_v<T>, int> = 0>
  void operator()(const T& v) {
    out_.number(static_cast<int64_t>(v));
  }
  template <class T>
  void operator()(const std::vector<T>& v) {
    out_.values(v);
  }
  template <class T>
  void operator()(const std::map<std::string, std::vector<T>>& m) {
    out_.count(m.size());
    for (const auto& [key, column] : m) {
      out_.text(key);
      out_.values(column);
    }
  }

 private:
  PackedBytes& out_;
};

class PackReader {
 public:
  explicit PackReader(UnpackedBytes& in) : in_(in) {}
  void operator()(std::string& s) { s = in_.text(); }
  template <class T, std::enable_if_t<std::is_integral_v<T>, int> = 0>
  void operator()(T& v) {
    v = static_cast<T>(in_.number());
  }
  template <class T>
  void operator()(std::vector<T>& v) {
    v = in_.values<T>();
  }
  template <class T>
  void operator()(std::map<std::string, std::vector<T>>& m) {
    m.clear();
    for (uint64_t i = 0, n = in_.count(); i < n; ++i) {
      const std::string key = in_.text();
      m[key] = in_.values<T>();
    }
  }

 private:
  UnpackedBytes& in_;
};

// A record through its field list (see the top of this file).
template <class Record, class Fields>
void pack_record(PackedBytes& out, const Record& r, const Fields& fields) {
  PackWriter w(out);
  fields(w, r);
}
template <class Record, class Fields>
Record unpack_record(UnpackedBytes& in, const Fields& fields) {
  Record r{};
  PackReader reader(in);
  fields(reader, r);
  return r;
}

}  // namespace pace::dist
