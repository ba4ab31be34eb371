#pragma once
// Containment of libhdf5 on untrusted files. The library trusts a file's metadata: a few
// changed bytes in an object header or a heap make it read out of bounds (SIGSEGV in
// H5HG_read, H5O__attr_exists), loop, or allocate without bound, and no check of ours can
// come first. So before a file is opened for reading, a forked child walks all of its
// metadata (every object header, attribute, dataset header, chunk index and variable-length
// value) under a time and memory limit; a crash or a timeout there becomes one pace::Error
// naming the file ("corrupt HDF5 file"), and the parent only ever touches files that HDF5
// got through once. Raw data is not read there: its bounds are checked by the library, and
// our own datasets carry Fletcher32 checksums (hdf5_io.cpp).
//
// A file that passed is remembered by (device, inode, size, modification time), so opening
// it again in the same process costs a stat().
#include <H5Ipublic.h>

#include <cstdint>
#include <string>

namespace pace::hdf5 {

// pace::Error unless the file's metadata can be walked without crashing or hanging.
// The time limit is 30 s plus 10 s per GiB, or PACE_HDF5_CHECK_TIMEOUT_S seconds if set.
void check_file_contained(const std::string& path);
// The walk itself, in this process (what the child runs; exposed for fuzzing and tests).
void walk_file_metadata(const std::string& path);
// Why a stored element type cannot be read safely, or "" when it can. The library converts
// elements in place in a buffer sized from the chunk it read, trusting the type's size: a
// float whose header claims 524,292 bytes (a few changed bytes, found by fuzz/fuzz_labels)
// made H5Dread copy 2 MiB out of a 16-byte chunk. Integers must be 1, 2, 4 or 8 bytes,
// floats 2, 4 or 8, and their bit fields must lie inside them; enums are checked through
// their base type; strings, as they are (the library bounds them).
std::string unsafe_element_type(hid_t type);
// Forgets which files passed, so the next open checks again (tests, benchmarks).
void forget_checked_files();
// How many contained checks this process has run (tests of the memory above).
int64_t contained_checks_run();

// The walk cannot catch everything: an out-of-bounds read inside libhdf5 faults or not
// depending on where the heap put the buffer, so a file the child got through may still
// crash the parent. For that the program (src/cli/main.cpp) installs a handler of fatal
// signals that, while a ReadingFile scope is open, prints one line naming the file and
// exits 1. The path is kept in a fixed buffer, readable from a signal handler.
class ReadingFile {
 public:
  explicit ReadingFile(const std::string& path);
  ~ReadingFile();
  ReadingFile(const ReadingFile&) = delete;
  ReadingFile& operator=(const ReadingFile&) = delete;

 private:
  std::string previous_;
};
// The file of the innermost open ReadingFile scope, "" when none. Async-signal-safe.
const char* file_being_read();

// The innermost message on HDF5's error stack after a failed call, e.g. "data error detected
// by Fletcher32 checksum"; empty when there is none.
std::string innermost_error_message();
// True when the last failure was a checksum mismatch.
bool last_error_was_checksum();

}  // namespace pace::hdf5
