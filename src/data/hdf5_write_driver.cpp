#include "data/hdf5_write_driver.h"

#include <H5FDpublic.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <new>
#include <unordered_map>
#include <vector>

#include "core/atomic_file.h"
#include "core/error.h"

namespace pace::hdf5 {

std::string WriteFailure::describe() const { return describe_write_error(error); }

void throw_if_failed(const WriteFailure& failure, const std::string& path, const std::string& what) {
  if (failure.failed()) throw_write_error(failure.error, path, what);
}

namespace {

// What H5Pset_driver copies into the property list: where to report.
struct DriverInfo {
  WriteFailure* failure;
};

constexpr size_t kPage = 4096;
using Page = std::vector<unsigned char>;

// What was written after a failure, by page; reads see it over the disk's bytes.
struct Overlay {
  std::unordered_map<uint64_t, Page> pages;
};

// The library's part (H5FD_t) comes first and the library holds a pointer to it, so this
// stays a standard-layout struct of plain fields.
struct File {
  H5FD_t pub;
  int fd;
  haddr_t eoa;
  haddr_t eof;
  dev_t device;
  ino_t inode;
  WriteFailure* failure;  // may be null: then failures are only kept in `failed`
  bool failed;
  Overlay* overlay;  // after a failure
};

File* as_file(H5FD_t* file) { return reinterpret_cast<File*>(file); }
const File* as_file(const H5FD_t* file) { return reinterpret_cast<const File*>(file); }

// The largest address the POSIX driver allows (off_t is signed).
constexpr haddr_t kMaxAddress = static_cast<haddr_t>(std::numeric_limits<off_t>::max());

void push_error(H5E_major_t major, H5E_minor_t minor, const char* function, const char* what) {
  H5Epush2(H5E_DEFAULT, __FILE__, function, __LINE__, H5E_ERR_CLS, major, minor, "%s", what);
}

void record(File* file, int error) {
  file->failed = true;
  if (file->failure && file->failure->error == 0) file->failure->error = error;
}

// Reads from the disk, zeros past its end (as the POSIX driver does). False on an I/O error.
bool read_disk(const File* file, haddr_t addr, size_t size, unsigned char* out) {
  while (size > 0) {
    ssize_t n = ::pread(file->fd, out, size, static_cast<off_t>(addr));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return false;
    if (n == 0) {
      std::memset(out, 0, size);
      return true;
    }
    size -= static_cast<size_t>(n);
    addr += static_cast<haddr_t>(n);
    out += n;
  }
  return true;
}

// The overlay page holding `page`, created from the disk's bytes when new.
Page& overlay_page(File* file, uint64_t page) {
  if (!file->overlay) file->overlay = new Overlay();
  auto it = file->overlay->pages.find(page);
  if (it != file->overlay->pages.end()) return it->second;
  Page& bytes = file->overlay->pages[page];
  bytes.assign(kPage, 0);
  // An unreadable page reads as zeros: it is only ever read back by the library closing
  // a file that is about to be removed.
  if (!read_disk(file, page * kPage, kPage, bytes.data())) std::fill(bytes.begin(), bytes.end(), 0);
  return bytes;
}

void* fapl_copy(const void* info) {
  auto* copy = static_cast<DriverInfo*>(std::malloc(sizeof(DriverInfo)));
  if (copy) std::memcpy(copy, info, sizeof(DriverInfo));
  return copy;
}

herr_t fapl_free(void* info) {
  std::free(info);
  return 0;
}

void* fapl_get(H5FD_t* h5file) {
  DriverInfo info{as_file(h5file)->failure};
  return fapl_copy(&info);
}

H5FD_t* open_file(const char* name, unsigned flags, hid_t fapl, haddr_t maxaddr) {
  if (!name || !*name || maxaddr == 0 || maxaddr == HADDR_UNDEF) {
    push_error(H5E_ARGS, H5E_BADVALUE, __func__, "invalid file name or address range");
    return nullptr;
  }
  int o_flags = (flags & H5F_ACC_RDWR) ? O_RDWR : O_RDONLY;
  if (flags & H5F_ACC_TRUNC) o_flags |= O_TRUNC;
  if (flags & H5F_ACC_CREAT) o_flags |= O_CREAT;
  if (flags & H5F_ACC_EXCL) o_flags |= O_EXCL;
  const int fd = ::open(name, o_flags | O_CLOEXEC, 0666);
  if (fd < 0) {
    push_error(H5E_FILE, H5E_CANTOPENFILE, __func__, std::strerror(errno));
    return nullptr;
  }
  struct stat st;
  if (::fstat(fd, &st) != 0) {
    push_error(H5E_FILE, H5E_BADFILE, __func__, std::strerror(errno));
    ::close(fd);
    return nullptr;
  }
  const auto* info = static_cast<const DriverInfo*>(H5Pget_driver_info(fapl));
  auto* file = static_cast<File*>(std::calloc(1, sizeof(File)));
  if (!file) {
    push_error(H5E_RESOURCE, H5E_NOSPACE, __func__, "out of memory");
    ::close(fd);
    return nullptr;
  }
  file->fd = fd;
  file->eof = static_cast<haddr_t>(st.st_size);
  file->device = st.st_dev;
  file->inode = st.st_ino;
  file->failure = info ? info->failure : nullptr;
  return &file->pub;
}

// Never fails: a failed close is what breaks the library (see the header). A close error
// (possible on network filesystems) is recorded like a failed write.
herr_t close_file(H5FD_t* h5file) {
  File* file = as_file(h5file);
  if (::close(file->fd) != 0 && !file->failed) record(file, errno);
  delete file->overlay;
  std::free(file);
  return 0;
}

int compare(const H5FD_t* a, const H5FD_t* b) {
  const File* f1 = as_file(a);
  const File* f2 = as_file(b);
  if (f1->device != f2->device) return f1->device < f2->device ? -1 : 1;
  if (f1->inode != f2->inode) return f1->inode < f2->inode ? -1 : 1;
  return 0;
}

herr_t query(const H5FD_t*, unsigned long* flags) {
  // What the POSIX driver allows: aggregated and accumulated metadata, sieved raw data.
  if (flags) {
    *flags = H5FD_FEAT_AGGREGATE_METADATA | H5FD_FEAT_ACCUMULATE_METADATA | H5FD_FEAT_DATA_SIEVE |
             H5FD_FEAT_AGGREGATE_SMALLDATA;
  }
  return 0;
}

haddr_t get_eoa(const H5FD_t* file, H5FD_mem_t) { return as_file(file)->eoa; }

herr_t set_eoa(H5FD_t* file, H5FD_mem_t, haddr_t addr) {
  as_file(file)->eoa = addr;
  return 0;
}

haddr_t get_eof(const H5FD_t* file, H5FD_mem_t) { return as_file(file)->eof; }

herr_t get_handle(H5FD_t* file, hid_t, void** handle) {
  *handle = &as_file(file)->fd;
  return 0;
}

bool out_of_range(haddr_t addr, size_t size) {
  return addr == HADDR_UNDEF || addr > kMaxAddress || size > kMaxAddress - addr;
}

herr_t read_bytes(H5FD_t* h5file, H5FD_mem_t, hid_t, haddr_t addr, size_t size, void* buffer) {
  File* file = as_file(h5file);
  if (out_of_range(addr, size)) {
    push_error(H5E_ARGS, H5E_OVERFLOW, __func__, "address out of range");
    return -1;
  }
  auto* out = static_cast<unsigned char*>(buffer);
  if (!file->failed) {
    if (read_disk(file, addr, size, out)) return 0;
    push_error(H5E_IO, H5E_READERROR, __func__, std::strerror(errno));
    return -1;
  }
  // After a failure: page by page, from memory where what was written since is kept.
  while (size > 0) {
    const uint64_t page = addr / kPage;
    const size_t offset = static_cast<size_t>(addr % kPage);
    const size_t n = std::min(size, kPage - offset);
    const Page* kept = nullptr;
    if (file->overlay) {
      auto it = file->overlay->pages.find(page);
      if (it != file->overlay->pages.end()) kept = &it->second;
    }
    if (kept) {
      std::memcpy(out, kept->data() + offset, n);
    } else if (!read_disk(file, addr, n, out)) {
      std::memset(out, 0, n);
    }
    addr += n;
    out += n;
    size -= n;
  }
  return 0;
}

herr_t write_bytes(H5FD_t* h5file, H5FD_mem_t, hid_t, haddr_t addr, size_t size, const void* buffer) {
  File* file = as_file(h5file);
  if (out_of_range(addr, size)) {
    push_error(H5E_ARGS, H5E_OVERFLOW, __func__, "address out of range");
    return -1;
  }
  const auto* in = static_cast<const unsigned char*>(buffer);
  if (addr + size > file->eof) file->eof = addr + size;
  while (!file->failed && size > 0) {
    ssize_t n = ::pwrite(file->fd, in, size, static_cast<off_t>(addr));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      record(file, n < 0 ? errno : ENOSPC);
      break;
    }
    size -= static_cast<size_t>(n);
    addr += static_cast<haddr_t>(n);
    in += n;
  }
  if (size == 0) return 0;
  // Failed: nothing more goes to the disk; kept in memory for reads (see the header).
  try {
    while (size > 0) {
      const uint64_t page = addr / kPage;
      const size_t offset = static_cast<size_t>(addr % kPage);
      const size_t n = std::min(size, kPage - offset);
      std::memcpy(overlay_page(file, page).data() + offset, in, n);
      addr += n;
      in += n;
      size -= n;
    }
  } catch (const std::bad_alloc&) {
    // No memory to keep it in: the library is told (which it may not survive, see the
    // header), as an exception must not unwind through its C frames.
    push_error(H5E_RESOURCE, H5E_NOSPACE, __func__, "out of memory for what a failed write could not store");
    return -1;
  }
  return 0;
}

// Sets the file's size to the end of the library's address space, as the POSIX driver does.
herr_t truncate_file(H5FD_t* h5file, hid_t, hbool_t) {
  File* file = as_file(h5file);
  if (file->eoa == file->eof) return 0;
  if (!file->failed && ::ftruncate(file->fd, static_cast<off_t>(file->eoa)) != 0) record(file, errno);
  file->eof = file->eoa;
  return 0;
}

H5FD_class_t make_class() {
  H5FD_class_t cls;
  std::memset(&cls, 0, sizeof cls);
  cls.name = "pace_write";
  cls.maxaddr = kMaxAddress;
  cls.fc_degree = H5F_CLOSE_WEAK;
  cls.fapl_size = sizeof(DriverInfo);
  cls.fapl_get = fapl_get;
  cls.fapl_copy = fapl_copy;
  cls.fapl_free = fapl_free;
  cls.open = open_file;
  cls.close = close_file;
  cls.cmp = compare;
  cls.query = query;
  cls.get_eoa = get_eoa;
  cls.set_eoa = set_eoa;
  cls.get_eof = get_eof;
  cls.get_handle = get_handle;
  cls.read = read_bytes;
  cls.write = write_bytes;
  cls.truncate = truncate_file;
  const H5FD_mem_t map[H5FD_MEM_NTYPES] = H5FD_FLMAP_DICHOTOMY;
  std::memcpy(cls.fl_map, map, sizeof map);
  return cls;
}

// Registered once a process (the library copies the class); the program never closes the
// library before it exits, which would forget the registration.
hid_t driver_id() {
  static const hid_t id = [] {
    static const H5FD_class_t cls = make_class();
    return H5FDregister(&cls);
  }();
  if (id < 0) throw Error("cannot register the HDF5 write driver");
  return id;
}

}  // namespace

H5::FileAccPropList write_access(WriteFailure* failure) {
  H5::FileAccPropList access;
  const DriverInfo info{failure};
  if (H5Pset_driver(access.getId(), driver_id(), &info) < 0) throw Error("cannot select the HDF5 write driver");
  return access;
}

}  // namespace pace::hdf5
