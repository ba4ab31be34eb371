#pragma once
// A dense row-major array whose first dimension is time. Episodes are columnar: one
// NdArray per field, never a vector of per-frame structs.
#include <cstdint>
#include <numeric>
#include <string>
#include <vector>

namespace pace {

template <class T>
struct NdArray {
  std::vector<int64_t> shape;  // shape[0] = number of frames T
  std::vector<T> values;       // row-major, size = product of shape

  NdArray() = default;
  explicit NdArray(std::vector<int64_t> shape_in, T fill = T())
      : shape(std::move(shape_in)), values(static_cast<size_t>(element_count(shape)), fill) {}

  static int64_t element_count(const std::vector<int64_t>& s) {
    if (s.empty()) return 0;
    return std::accumulate(s.begin(), s.end(), int64_t{1}, std::multiplies<int64_t>());
  }
  bool empty() const { return shape.empty(); }
  int64_t rows() const { return shape.empty() ? 0 : shape[0]; }
  // Elements per frame: product of all dimensions after the first.
  int64_t row_size() const {
    if (shape.empty()) return 0;
    int64_t n = 1;
    for (size_t i = 1; i < shape.size(); ++i) n *= shape[i];
    return n;
  }
  T* row(int64_t t) { return values.data() + t * row_size(); }
  const T* row(int64_t t) const { return values.data() + t * row_size(); }
  T& at(int64_t t, int64_t j) { return values[static_cast<size_t>(t * row_size() + j)]; }
  const T& at(int64_t t, int64_t j) const { return values[static_cast<size_t>(t * row_size() + j)]; }
  // Appends one frame of row_size() values (shape[1:] must already be set).
  void push_row(const T* data) {
    values.insert(values.end(), data, data + row_size());
    shape[0] += 1;
  }
};

std::string shape_to_string(const std::vector<int64_t>& shape);

}  // namespace pace
