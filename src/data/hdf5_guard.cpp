#include "data/hdf5_guard.h"

#include <H5Cpp.h>
#include <sys/stat.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <set>
#include <tuple>
#include <vector>

#include "core/child_process.h"
#include "core/error.h"
#include "data/hdf5_io.h"

namespace pace::hdf5 {

namespace {

// No attribute or variable-length dataset we read comes near this; a header claiming more
// is corrupt, and reading it would only allocate.
constexpr size_t kMaxWalkBytes = size_t{256} << 20;
// A chunk index with more entries than this is corrupt for any file we read.
constexpr hsize_t kMaxChunks = hsize_t{1} << 24;

// Closes an HDF5 identifier of any kind when it goes out of scope.
class Id {
 public:
  explicit Id(hid_t id) : id_(id) {}
  ~Id() {
    if (id_ >= 0) H5Idec_ref(id_);
  }
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
  hid_t get() const { return id_; }
  bool ok() const { return id_ >= 0; }

 private:
  hid_t id_;
};

struct Walk {
  std::string path;
  std::string where;  // the object being walked, for the error
  std::string key;
  std::string error;  // set by a callback that stops the walk
};

[[noreturn]] void walk_fail(const Walk& walk, const std::string& message) {
  std::string detail = innermost_error_message();
  throw Error(message + (detail.empty() ? "" : ": " + detail), {walk.path, walk.where, walk.key});
}

// Reads every element of an attribute or dataset whose type needs the heap (variable-length
// strings and sequences, as h5py writes them): that is where H5HG_read trusts the file.
bool needs_heap(hid_t type) {
  return H5Tdetect_class(type, H5T_VLEN) > 0 || (H5Tget_class(type) == H5T_STRING && H5Tis_variable_str(type) > 0);
}

void read_whole(Walk& walk, hid_t object, bool is_attribute) {
  Id type(is_attribute ? H5Aget_type(object) : H5Dget_type(object));
  Id space(is_attribute ? H5Aget_space(object) : H5Dget_space(object));
  if (!type.ok() || !space.ok()) walk_fail(walk, "cannot read the type or shape");
  const std::string unsafe = unsafe_element_type(type.get());
  if (!unsafe.empty()) walk_fail(walk, unsafe);
  const hssize_t points = H5Sget_simple_extent_npoints(space.get());
  if (points < 0) walk_fail(walk, "cannot read the shape");
  if (!is_attribute && !needs_heap(type.get())) return;  // raw data: bounds-checked by the library
  Id memory_type(H5Tget_native_type(type.get(), H5T_DIR_DEFAULT));
  if (!memory_type.ok()) walk_fail(walk, "unsupported data type");
  const size_t element = H5Tget_size(memory_type.get());
  if (element == 0 || static_cast<size_t>(points) > kMaxWalkBytes / element) {
    walk_fail(walk, "claims " + std::to_string(points) + " elements of " + std::to_string(element) + " bytes");
  }
  std::vector<unsigned char> buffer(static_cast<size_t>(points) * element + 1, 0);
  herr_t read = is_attribute ? H5Aread(object, memory_type.get(), buffer.data())
                             : H5Dread(object, memory_type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, buffer.data());
  if (read < 0) walk_fail(walk, is_attribute ? "cannot read attribute" : "cannot read dataset");
  if (needs_heap(memory_type.get())) H5Dvlen_reclaim(memory_type.get(), space.get(), H5P_DEFAULT, buffer.data());
}

herr_t walk_attribute(hid_t location, const char* name, const H5A_info_t*, void* data) {
  Walk& walk = *static_cast<Walk*>(data);
  try {
    walk.key = name;
    Id attribute(H5Aopen(location, name, H5P_DEFAULT));
    if (!attribute.ok()) walk_fail(walk, "cannot open attribute");
    read_whole(walk, attribute.get(), true);
    walk.key.clear();
  } catch (const Error& e) {
    walk.error = e.message();
    return -1;
  }
  return 0;
}

void walk_dataset(Walk& walk, hid_t dataset) {
  read_whole(walk, dataset, false);
  Id plist(H5Dget_create_plist(dataset));
  if (!plist.ok()) walk_fail(walk, "cannot read the storage layout");
  const int filters = H5Pget_nfilters(plist.get());
  if (filters < 0) walk_fail(walk, "cannot read the filter pipeline");
  if (H5Pget_layout(plist.get()) != H5D_CHUNKED) return;
  Id space(H5Dget_space(dataset));
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0 || rank > H5S_MAX_RANK) walk_fail(walk, "cannot read the shape");
  hsize_t chunks = 0;
  if (H5Dget_num_chunks(dataset, space.get(), &chunks) < 0) walk_fail(walk, "cannot read the chunk index");
  if (chunks > kMaxChunks) walk_fail(walk, "claims " + std::to_string(chunks) + " chunks");
  std::vector<hsize_t> offset(static_cast<size_t>(rank) + 1);
  for (hsize_t i = 0; i < chunks; ++i) {
    unsigned filter_mask = 0;
    haddr_t address = 0;
    hsize_t size = 0;
    if (H5Dget_chunk_info(dataset, space.get(), i, offset.data(), &filter_mask, &address, &size) < 0) {
      walk_fail(walk, "cannot read the chunk index");
    }
  }
}

herr_t walk_object(hid_t root, const char* name, const H5O_info_t* info, void* data) {
  Walk& walk = *static_cast<Walk*>(data);
  try {
    walk.where = name;
    walk.key.clear();
    Id object(H5Oopen(root, name, H5P_DEFAULT));
    if (!object.ok()) walk_fail(walk, "cannot open object");
    hsize_t index = 0;
    if (H5Aiterate2(object.get(), H5_INDEX_NAME, H5_ITER_NATIVE, &index, walk_attribute, &walk) < 0) {
      if (walk.error.empty()) walk_fail(walk, "cannot list attributes");
      throw Error(walk.error, {walk.path, walk.where, walk.key});
    }
    if (info->type == H5O_TYPE_DATASET) walk_dataset(walk, object.get());
    if (info->type == H5O_TYPE_GROUP) {
      H5G_info_t group;
      if (H5Gget_info(object.get(), &group) < 0) walk_fail(walk, "cannot list group");
    }
  } catch (const Error& e) {
    walk.error = e.message();
    return -1;
  }
  return 0;
}

using FileKey = std::tuple<dev_t, ino_t, off_t, int64_t, int64_t>;

std::mutex& checked_mutex() {
  static std::mutex mutex;
  return mutex;
}

int64_t checks_run = 0;  // guarded by checked_mutex()

std::set<FileKey>& checked_files() {
  static std::set<FileKey> files;
  return files;
}

double timeout_for(const struct stat& st) {
  if (const char* env = std::getenv("PACE_HDF5_CHECK_TIMEOUT_S")) {
    char* end = nullptr;
    double value = std::strtod(env, &end);
    if (end != env && value > 0) return value;
  }
  return 30.0 + 10.0 * static_cast<double>(st.st_size) / double(int64_t{1} << 30);
}

}  // namespace

std::string unsafe_element_type(hid_t type) {
  const H5T_class_t cls = H5Tget_class(type);
  const size_t size = H5Tget_size(type);
  if (cls == H5T_NO_CLASS || size == 0) return "unreadable element type";
  auto bits_inside = [&](size_t first, size_t count) { return first + count <= 8 * size; };
  if (cls == H5T_INTEGER) {
    if (size != 1 && size != 2 && size != 4 && size != 8) {
      return "unsupported integer of " + std::to_string(size) + " bytes (corrupt file?)";
    }
    const int offset = H5Tget_offset(type);
    const size_t precision = H5Tget_precision(type);
    if (offset < 0 || precision == 0 || !bits_inside(static_cast<size_t>(offset), precision)) {
      return "integer type with bit fields outside its " + std::to_string(size) + " bytes (corrupt file?)";
    }
    return "";
  }
  if (cls == H5T_FLOAT) {
    if (size != 2 && size != 4 && size != 8) {
      return "unsupported float of " + std::to_string(size) + " bytes (corrupt file?)";
    }
    const int offset = H5Tget_offset(type);
    const size_t precision = H5Tget_precision(type);
    size_t sign = 0, exponent_pos = 0, exponent_bits = 0, mantissa_pos = 0, mantissa_bits = 0;
    if (offset < 0 || precision == 0 || !bits_inside(static_cast<size_t>(offset), precision) ||
        H5Tget_fields(type, &sign, &exponent_pos, &exponent_bits, &mantissa_pos, &mantissa_bits) < 0 ||
        exponent_bits == 0 || mantissa_bits == 0 || sign >= precision || exponent_pos + exponent_bits > precision ||
        mantissa_pos + mantissa_bits > precision) {
      return "float type with bit fields outside its " + std::to_string(size) + " bytes (corrupt file?)";
    }
    return "";
  }
  if (cls == H5T_ENUM) {
    Id base(H5Tget_super(type));
    if (!base.ok()) return "unreadable enum type";
    return unsafe_element_type(base.get());
  }
  return "";
}

void walk_file_metadata(const std::string& path) {
  quiet();
  Walk walk;
  walk.path = path;
  if (H5Fis_hdf5(path.c_str()) <= 0) throw Error("not an HDF5 file", {path, "", ""});
  Id file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT));
  if (!file.ok()) walk_fail(walk, "cannot open as HDF5 (truncated or corrupt?)");
  if (H5Ovisit2(file.get(), H5_INDEX_NAME, H5_ITER_NATIVE, walk_object, &walk, H5O_INFO_BASIC) < 0) {
    if (walk.error.empty()) walk_fail(walk, "cannot walk the file's objects");
    std::string where = walk.where == "." ? "" : walk.where;
    throw Error(walk.error, {path, where, walk.key});
  }
}

void check_file_contained(const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) throw Error("no such file", {path, "", ""});
  const FileKey key{st.st_dev, st.st_ino, st.st_size, static_cast<int64_t>(st.st_mtim.tv_sec),
                    static_cast<int64_t>(st.st_mtim.tv_nsec)};
  {
    std::lock_guard<std::mutex> lock(checked_mutex());
    if (checked_files().count(key)) return;
    ++checks_run;
  }
  ChildLimits limits;
  limits.timeout_s = timeout_for(st);
  ChildOutcome outcome;
  try {
    outcome = run_in_child([&path] { walk_file_metadata(path); }, limits);
  } catch (const Error&) {
    // No child process to be had (a process limit, strict overcommit): read as before the
    // check existed rather than refuse every file.
    return;
  }
  switch (outcome.status) {
    case ChildOutcome::Status::kOk:
      break;
    case ChildOutcome::Status::kError: {
      ErrorContext context = outcome.context;
      if (context.file.empty()) context.file = path;
      throw Error(outcome.message, context);
    }
    case ChildOutcome::Status::kCrashed: {
      std::string how = outcome.signal ? " (signal " + std::to_string(outcome.signal) + ", " +
                                             std::string(strsignal(outcome.signal)) + ")"
                                       : "";
      throw Error("corrupt HDF5 file: the HDF5 library crashed reading its metadata" + how, {path, "", ""});
    }
    case ChildOutcome::Status::kTimedOut: {
      char seconds[32];
      std::snprintf(seconds, sizeof seconds, "%.0f", limits.timeout_s);
      throw Error(std::string("corrupt HDF5 file: reading its metadata did not finish within ") + seconds + " s",
                  {path, "", ""});
    }
  }
  std::lock_guard<std::mutex> lock(checked_mutex());
  checked_files().insert(key);
}

int64_t contained_checks_run() {
  std::lock_guard<std::mutex> lock(checked_mutex());
  return checks_run;
}

namespace {
char reading_path[4096] = "";
}  // namespace

ReadingFile::ReadingFile(const std::string& path) : previous_(reading_path) {
  const size_t n = std::min(path.size(), sizeof reading_path - 1);
  std::memcpy(reading_path, path.data(), n);
  reading_path[n] = '\0';
}

ReadingFile::~ReadingFile() {
  const size_t n = std::min(previous_.size(), sizeof reading_path - 1);
  std::memcpy(reading_path, previous_.data(), n);
  reading_path[n] = '\0';
}

const char* file_being_read() { return reading_path; }

void forget_checked_files() {
  std::lock_guard<std::mutex> lock(checked_mutex());
  checked_files().clear();
}

namespace {

struct StackScan {
  std::string innermost;
  bool checksum = false;
};

herr_t scan_error(unsigned n, const H5E_error2_t* error, void* data) {
  auto& scan = *static_cast<StackScan*>(data);
  std::string desc = error->desc ? error->desc : "";
  if (n == 0) scan.innermost = desc;
  if (desc.find("Fletcher32") != std::string::npos || desc.find("checksum") != std::string::npos) {
    scan.checksum = true;
  }
  return 0;
}

StackScan scan_stack() {
  StackScan scan;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, scan_error, &scan);
  return scan;
}

}  // namespace

std::string innermost_error_message() { return scan_stack().innermost; }
bool last_error_was_checksum() { return scan_stack().checksum; }

}  // namespace pace::hdf5
