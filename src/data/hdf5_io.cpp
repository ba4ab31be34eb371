#include "data/hdf5_io.h"

#include <filesystem>
#include <mutex>

#include "core/error.h"
#include "data/hdf5_guard.h"
#include "data/hdf5_write_driver.h"

namespace pace::hdf5 {

namespace {

std::string object_name(const H5::H5Object& object) {
  try {
    return object.getObjName();
  } catch (...) {
    return "";
  }
}

std::string file_name(const H5::H5Object& object) {
  try {
    return object.getFileName();
  } catch (...) {
    return "";
  }
}

[[noreturn]] void fail(const H5::H5Object& object, const std::string& key, const std::string& message) {
  std::string where = object_name(object);
  if (!where.empty() && where[0] == '/') where = where.substr(1);
  throw Error(message, {file_name(object), where, key});
}

// Refuses an element type whose conversion could read past the library's buffer.
void check_element_type(const H5::H5Object& object, const std::string& key, const H5::DataType& type) {
  const std::string unsafe = unsafe_element_type(type.getId());
  if (!unsafe.empty()) fail(object, key, unsafe);
}

}  // namespace

void quiet() {
  static std::once_flag once;
  std::call_once(once, [] { H5::Exception::dontPrint(); });
}

H5::H5File open_read(const std::string& path) {
  quiet();
  if (!std::filesystem::exists(path)) throw Error("no such file", {path, "", ""});
  if (!std::filesystem::is_regular_file(path)) throw Error("not a regular file", {path, "", ""});
  check_file_contained(path);
  try {
    if (!H5::H5File::isHdf5(path)) throw Error("not an HDF5 file", {path, "", ""});
    return H5::H5File(path, H5F_ACC_RDONLY);
  } catch (const H5::Exception& e) {
    throw Error("cannot open as HDF5 (truncated or corrupt?): " + e.getDetailMsg(), {path, "", ""});
  }
}

H5::H5File create_truncate(const std::string& path, WriteFailure* failure) {
  quiet();
  try {
    // Our datasets are chunked for their checksums, most in one chunk: B-tree nodes of the
    // default rank (32) would cost ~2 KB of index per dataset; rank 2 costs ~200 bytes.
    H5::FileCreatPropList create;
    if (H5Pset_istore_k(create.getId(), 2) < 0) throw Error("cannot set the chunk index rank", {path, "", ""});
    return H5::H5File(path, H5F_ACC_TRUNC, create, write_access(failure));
  } catch (const H5::Exception& e) {
    throw Error("cannot create HDF5 file: " + e.getDetailMsg(), {path, "", ""});
  }
}

H5::H5File open_read_write(const std::string& path, WriteFailure* failure) {
  quiet();
  try {
    if (!H5::H5File::isHdf5(path)) throw Error("not an HDF5 file", {path, "", ""});
    return H5::H5File(path, H5F_ACC_RDWR, H5::FileCreatPropList::DEFAULT, write_access(failure));
  } catch (const H5::Exception& e) {
    throw Error("cannot open HDF5 file for writing: " + e.getDetailMsg(), {path, "", ""});
  }
}

bool has_child(const H5::Group& group, const std::string& name) {
  // H5Lexists on each path component, so "obs/state" works when "obs" is missing.
  std::string prefix;
  size_t start = 0;
  while (start <= name.size()) {
    size_t slash = name.find('/', start);
    std::string part = name.substr(start, slash == std::string::npos ? std::string::npos : slash - start);
    prefix += (prefix.empty() ? "" : "/") + part;
    if (H5Lexists(group.getId(), prefix.c_str(), H5P_DEFAULT) <= 0) return false;
    if (slash == std::string::npos) break;
    start = slash + 1;
  }
  return true;
}

std::vector<std::string> child_names(const H5::Group& group) {
  std::vector<std::string> names;
  hsize_t n = group.getNumObjs();
  names.reserve(n);
  for (hsize_t i = 0; i < n; ++i) names.push_back(group.getObjnameByIdx(i));
  return names;
}

bool has_attr(const H5::H5Object& object, const std::string& name) { return object.attrExists(name); }

std::optional<int64_t> read_int_attr(const H5::H5Object& object, const std::string& name) {
  if (!object.attrExists(name)) return std::nullopt;
  try {
    H5::Attribute attr = object.openAttribute(name);
    H5T_class_t cls = attr.getTypeClass();
    if (attr.getSpace().getSimpleExtentNpoints() != 1) fail(object, name, "expected a scalar attribute");
    check_element_type(object, name, attr.getDataType());
    if (cls == H5T_INTEGER) {
      int64_t value = 0;
      attr.read(H5::PredType::NATIVE_INT64, &value);
      return value;
    }
    if (cls == H5T_ENUM) {  // h5py stores numpy bools as a 1-byte enum
      H5::DataType type = attr.getDataType();
      std::vector<unsigned char> raw(type.getSize(), 0);
      attr.read(type, raw.data());
      int64_t value = 0;
      for (unsigned char b : raw) value |= b;
      return value;
    }
    if (cls == H5T_FLOAT) {
      double value = 0;
      attr.read(H5::PredType::NATIVE_DOUBLE, &value);
      return static_cast<int64_t>(value);
    }
  } catch (const H5::Exception& e) {
    fail(object, name, "cannot read attribute: " + e.getDetailMsg());
  }
  fail(object, name, "expected an integer attribute");
}

std::optional<double> read_double_attr(const H5::H5Object& object, const std::string& name) {
  if (!object.attrExists(name)) return std::nullopt;
  try {
    H5::Attribute attr = object.openAttribute(name);
    H5T_class_t cls = attr.getTypeClass();
    if (cls != H5T_FLOAT && cls != H5T_INTEGER) fail(object, name, "expected a numeric attribute");
    if (attr.getSpace().getSimpleExtentNpoints() != 1) fail(object, name, "expected a scalar attribute");
    check_element_type(object, name, attr.getDataType());
    double value = 0;
    attr.read(H5::PredType::NATIVE_DOUBLE, &value);
    return value;
  } catch (const H5::Exception& e) {
    fail(object, name, "cannot read attribute: " + e.getDetailMsg());
  }
}

std::optional<std::string> read_string_attr(const H5::H5Object& object, const std::string& name) {
  if (!object.attrExists(name)) return std::nullopt;
  try {
    H5::Attribute attr = object.openAttribute(name);
    if (attr.getTypeClass() != H5T_STRING) fail(object, name, "expected a string attribute");
    // One value: reading a longer one into a single string would overrun it.
    if (attr.getSpace().getSimpleExtentNpoints() != 1) fail(object, name, "expected a scalar attribute");
    std::string value;
    attr.read(attr.getStrType(), value);
    // Fixed-length strings come back padded with NULs.
    while (!value.empty() && value.back() == '\0') value.pop_back();
    return value;
  } catch (const H5::Exception& e) {
    fail(object, name, "cannot read attribute: " + e.getDetailMsg());
  }
}

void write_int_attr(H5::H5Object& object, const std::string& name, int64_t value) {
  try {
    if (object.attrExists(name)) object.removeAttr(name);
    H5::Attribute attr = object.createAttribute(name, H5::PredType::NATIVE_INT64, H5::DataSpace(H5S_SCALAR));
    attr.write(H5::PredType::NATIVE_INT64, &value);
  } catch (const H5::Exception& e) {
    fail(object, name, "cannot write attribute: " + e.getDetailMsg());
  }
}

void write_double_attr(H5::H5Object& object, const std::string& name, double value) {
  try {
    if (object.attrExists(name)) object.removeAttr(name);
    H5::Attribute attr = object.createAttribute(name, H5::PredType::NATIVE_DOUBLE, H5::DataSpace(H5S_SCALAR));
    attr.write(H5::PredType::NATIVE_DOUBLE, &value);
  } catch (const H5::Exception& e) {
    fail(object, name, "cannot write attribute: " + e.getDetailMsg());
  }
}

void write_string_attr(H5::H5Object& object, const std::string& name, const std::string& value) {
  try {
    if (object.attrExists(name)) object.removeAttr(name);
    H5::StrType type(H5::PredType::C_S1, H5T_VARIABLE);
    type.setCset(H5T_CSET_UTF8);
    H5::Attribute attr = object.createAttribute(name, type, H5::DataSpace(H5S_SCALAR));
    attr.write(type, value);
  } catch (const H5::Exception& e) {
    fail(object, name, "cannot write attribute: " + e.getDetailMsg());
  }
}

std::vector<int64_t> dataset_shape(const H5::DataSet& dataset) {
  H5::DataSpace space = dataset.getSpace();
  int rank = space.getSimpleExtentNdims();
  std::vector<hsize_t> dims(static_cast<size_t>(rank));
  if (rank > 0) space.getSimpleExtentDims(dims.data());
  return std::vector<int64_t>(dims.begin(), dims.end());
}

H5T_class_t dataset_class(const H5::DataSet& dataset) { return dataset.getTypeClass(); }

namespace {

// Deflate on the image streams we write reaches ~10x; a stream 1000x smaller than its
// header claims is corrupt (or a decompression bomb).
constexpr uint64_t kMaxCompression = 1000;
// Datasets we write are chunked (Fletcher32 needs chunks) in chunks of at most this size.
constexpr uint64_t kChecksumChunkBytes = uint64_t{1} << 20;

uint64_t checked_bytes(const H5::Group& group, const std::string& name, const std::vector<int64_t>& shape,
                       size_t element_size) {
  uint64_t count = element_size;
  for (int64_t d : shape) {
    if (d < 0 || (d > 0 && count > (uint64_t{1} << 62) / static_cast<uint64_t>(d))) {
      fail(group, name, "header claims an impossible shape " + shape_to_string(shape));
    }
    count *= static_cast<uint64_t>(d);
  }
  return count;
}

// A failed read: a checksum mismatch is named as such, anything else as what HDF5 said.
[[noreturn]] void fail_read(const H5::Group& group, const std::string& name, const H5::Exception& e) {
  if (last_error_was_checksum()) {
    fail(group, name, "checksum mismatch: the data changed after it was written (corrupt file)");
  }
  std::string detail = innermost_error_message();
  fail(group, name,
       "cannot read dataset (truncated or corrupt file?): " + (detail.empty() ? e.getDetailMsg() : detail));
}

H5::DataSet open_dataset(const H5::Group& group, const std::string& name) {
  if (!has_child(group, name)) fail(group, name, "missing dataset");
  try {
    return group.openDataSet(name);
  } catch (const H5::Exception& e) {
    fail(group, name, "cannot open dataset: " + e.getDetailMsg());
  }
}

template <class T>
NdArray<T> read_array(const H5::Group& group, const std::string& name, const H5::PredType& type, H5T_class_t expected,
                      const char* expected_name) {
  H5::DataSet dataset = open_dataset(group, name);
  H5T_class_t cls = dataset.getTypeClass();
  // Integers convert to float and back; strings or compounds do not.
  bool ok = cls == expected || (cls == H5T_INTEGER && expected == H5T_FLOAT) ||
            (cls == H5T_FLOAT && expected == H5T_INTEGER && false);
  if (!ok) fail(group, name, std::string("expected ") + expected_name + " data");
  check_element_type(group, name, dataset.getDataType());
  NdArray<T> array;
  array.shape = dataset_shape(dataset);
  if (array.shape.empty()) fail(group, name, "expected an array, got a scalar");
  // The header's extent is not trusted with an allocation: it must fit in memory and, as no
  // filter we write shrinks data by more than kMaxCompression, agree with the bytes stored.
  const uint64_t bytes = checked_bytes(group, name, array.shape, sizeof(T));
  const uint64_t stored = dataset.getStorageSize();
  // Unchunked (contiguous, compact) data is stored unfiltered: every byte must be there.
  if (dataset.getCreatePlist().getLayout() != H5D_CHUNKED &&
      checked_bytes(group, name, array.shape, dataset.getDataType().getSize()) > stored) {
    fail(group, name,
         "header claims " + shape_to_string(array.shape) + " but the file stores only " + std::to_string(stored) +
             " bytes (truncated or corrupt file?)");
  }
  if (bytes > stored * kMaxCompression + (uint64_t{1} << 20)) {
    fail(group, name,
         "header claims " + shape_to_string(array.shape) + " but the file stores only " + std::to_string(stored) +
             " bytes (corrupt file?)");
  }
  try {
    array.values.resize(static_cast<size_t>(bytes / sizeof(T)));
  } catch (const std::bad_alloc&) {
    fail(group, name, "not enough memory for " + shape_to_string(array.shape));
  }
  try {
    if (!array.values.empty()) dataset.read(array.values.data(), type);
  } catch (const H5::Exception& e) {
    fail_read(group, name, e);
  }
  return array;
}

template <class T>
void write_array(H5::Group& group, const std::string& name, const std::vector<int64_t>& shape, const T* data,
                 const H5::PredType& type, int64_t chunk_rows, int level) {
  std::vector<hsize_t> dims(shape.begin(), shape.end());
  H5::DataSpace space(static_cast<int>(dims.size()), dims.data());
  H5::DSetCreatPropList plist;
  const int64_t count = NdArray<T>::element_count(shape);
  if (!dims.empty() && count > 0) {
    // Every dataset we write carries a Fletcher32 checksum per chunk, checked on every read.
    const uint64_t row_bytes = static_cast<uint64_t>(count) / dims[0] * sizeof(T);
    const hsize_t rows = chunk_rows > 0 ? static_cast<hsize_t>(chunk_rows)
                                        : static_cast<hsize_t>(std::max<uint64_t>(1, kChecksumChunkBytes / row_bytes));
    std::vector<hsize_t> chunk = dims;
    chunk[0] = std::min<hsize_t>(dims[0], rows);
    plist.setChunk(static_cast<int>(chunk.size()), chunk.data());
    if (level > 0) plist.setDeflate(level);
    plist.setFletcher32();
  }
  try {
    H5::DataSet dataset = group.createDataSet(name, type, space, plist);
    if (NdArray<T>::element_count(shape) > 0) dataset.write(data, type);
  } catch (const H5::Exception& e) {
    fail(group, name, "cannot write dataset: " + e.getDetailMsg());
  }
}

}  // namespace

NdArray<float> read_float_array(const H5::Group& group, const std::string& name) {
  return read_array<float>(group, name, H5::PredType::NATIVE_FLOAT, H5T_FLOAT, "floating-point");
}

NdArray<uint8_t> read_u8_array(const H5::Group& group, const std::string& name) {
  H5::DataSet dataset = open_dataset(group, name);
  if (dataset.getTypeClass() != H5T_INTEGER || dataset.getDataType().getSize() != 1) {
    fail(group, name, "expected uint8 image data");
  }
  return read_array<uint8_t>(group, name, H5::PredType::NATIVE_UINT8, H5T_INTEGER, "uint8");
}

std::vector<int16_t> read_i16_vector(const H5::Group& group, const std::string& name) {
  auto array = read_array<int16_t>(group, name, H5::PredType::NATIVE_INT16, H5T_INTEGER, "integer");
  if (array.shape.size() != 1) fail(group, name, "expected a 1-D dataset, got " + shape_to_string(array.shape));
  return std::move(array.values);
}

std::vector<float> read_float_vector(const H5::Group& group, const std::string& name) {
  auto array = read_float_array(group, name);
  if (array.shape.size() != 1) fail(group, name, "expected a 1-D dataset, got " + shape_to_string(array.shape));
  return std::move(array.values);
}

void write_float_array(H5::Group& group, const std::string& name, const NdArray<float>& array, int64_t chunk_rows,
                       int level) {
  write_array(group, name, array.shape, array.values.data(), H5::PredType::NATIVE_FLOAT, chunk_rows, level);
}

void write_u8_array(H5::Group& group, const std::string& name, const NdArray<uint8_t>& array, int64_t chunk_rows,
                    int level) {
  write_array(group, name, array.shape, array.values.data(), H5::PredType::NATIVE_UINT8, chunk_rows, level);
}

void write_i16_vector(H5::Group& group, const std::string& name, const std::vector<int16_t>& v) {
  write_array(group, name, {static_cast<int64_t>(v.size())}, v.data(), H5::PredType::NATIVE_INT16, 0, 0);
}

void write_float_vector(H5::Group& group, const std::string& name, const std::vector<float>& v) {
  write_array(group, name, {static_cast<int64_t>(v.size())}, v.data(), H5::PredType::NATIVE_FLOAT, 0, 0);
}

void write_u8_vector(H5::Group& group, const std::string& name, const std::vector<uint8_t>& v) {
  write_array(group, name, {static_cast<int64_t>(v.size())}, v.data(), H5::PredType::NATIVE_UINT8, 0, 0);
}

void write_string_list(H5::Group& group, const std::string& name, const std::vector<std::string>& v) {
  size_t width = 1;
  for (const auto& s : v) width = std::max(width, s.size());
  std::vector<char> buffer(width * v.size(), '\0');
  for (size_t i = 0; i < v.size(); ++i) std::copy(v[i].begin(), v[i].end(), buffer.begin() + i * width);
  H5::StrType type(H5::PredType::C_S1, width);
  type.setStrpad(H5T_STR_NULLPAD);
  hsize_t dims[1] = {v.size()};
  H5::DataSpace space(1, dims);
  H5::DSetCreatPropList plist;
  if (!v.empty()) {
    plist.setChunk(1, dims);
    plist.setFletcher32();
  }
  try {
    if (has_child(group, name)) group.unlink(name);
    H5::DataSet dataset = group.createDataSet(name, type, space, plist);
    if (!v.empty()) dataset.write(buffer.data(), type);
  } catch (const H5::Exception& e) {
    fail(group, name, "cannot write string list: " + e.getDetailMsg());
  }
}

std::vector<std::string> read_string_list(const H5::Group& group, const std::string& name) {
  H5::DataSet dataset = open_dataset(group, name);
  if (dataset.getTypeClass() != H5T_STRING) fail(group, name, "expected a list of strings");
  auto shape = dataset_shape(dataset);
  if (shape.size() != 1) fail(group, name, "expected a 1-D list of strings");
  size_t n = static_cast<size_t>(shape[0]);
  H5::StrType file_type = dataset.getStrType();
  const uint64_t bytes =
      checked_bytes(group, name, shape, file_type.isVariableStr() ? sizeof(char*) : file_type.getSize());
  if (bytes > dataset.getStorageSize() * kMaxCompression + (uint64_t{1} << 20)) {
    fail(group, name,
         "header claims " + std::to_string(n) + " names but the file stores only " +
             std::to_string(dataset.getStorageSize()) + " bytes (corrupt file?)");
  }
  std::vector<std::string> out;
  out.reserve(n);
  try {
    if (file_type.isVariableStr()) {
      H5::StrType type(H5::PredType::C_S1, H5T_VARIABLE);
      std::vector<char*> pointers(n, nullptr);
      if (n) dataset.read(pointers.data(), type);
      for (char* p : pointers) out.emplace_back(p ? p : "");
      if (n) {
        H5::DataSpace space = dataset.getSpace();
        H5Dvlen_reclaim(type.getId(), space.getId(), H5P_DEFAULT, pointers.data());
      }
    } else {
      size_t width = file_type.getSize();
      H5::StrType type(H5::PredType::C_S1, width);
      type.setStrpad(H5T_STR_NULLPAD);  // NULLTERM would drop the last character of a full-width name
      std::vector<char> buffer(width * n, '\0');
      if (n) dataset.read(buffer.data(), type);
      for (size_t i = 0; i < n; ++i) {
        std::string s(buffer.data() + i * width, width);
        while (!s.empty() && (s.back() == '\0' || s.back() == ' ')) s.pop_back();
        out.push_back(s);
      }
    }
  } catch (const H5::Exception& e) {
    if (last_error_was_checksum())
      fail(group, name, "checksum mismatch: the data changed after it was written (corrupt file)");
    fail(group, name, "cannot read string list: " + e.getDetailMsg());
  }
  return out;
}

}  // namespace pace::hdf5
