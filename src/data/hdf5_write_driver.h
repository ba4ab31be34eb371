#pragma once
// The file driver under every HDF5 file we write (stores, labels).
//
// Why not libhdf5's own POSIX driver: when a write fails (a full disk), libhdf5 1.10.8 cannot
// close the file any more. H5Fclose tries to flush the dirty cache again, fails again, and
// H5F__dest then destroys the file object anyway (its shared part set to NULL, the block
// returned to HDF5's free list) while H5I_dec_ref keeps the identifier whose free callback
// failed; the next call on it -- ~H5File after close() threw, H5close at exit -- dereferences
// NULL in H5F__close (gdb and valgrind; h5py on the same library faults the same way): the
// store writer exited 139 on a full disk. No call sequence of the public API gets out of
// that state, and checking the free space first would race with other writers.
//
// So this driver never reports a failed write to the library. It writes with pwrite() like
// the POSIX driver; the first failed write is recorded (errno) in a WriteFailure owned by
// the writer, and from then on nothing more goes to the disk: what the library writes is
// kept in memory pages instead, so that what it reads back is what it wrote and its view of
// the file stays whole (dropping data instead would let it read garbage metadata, which is
// how corrupt files crash it). The library then closes the file normally; the writer sees
// the recorded failure, says so in one line and removes the temporary file. Until a failure
// nothing is held in memory (the fast path streams to the disk, as before); after one, the
// writers stop at the end of the episode being written, so what is held is bounded by that
// episode (already in memory as the Episode being written) and the library's caches.
// It takes no file locks (libhdf5's driver does): it only opens our own temporary files,
// which no other process opens. The files it writes are ordinary HDF5 files (no driver
// information in the superblock), read by libhdf5's own driver, h5py and robomimic.
#include <H5Cpp.h>

#include <string>

namespace pace::hdf5 {

// What went wrong under one file being written. Owned by the writer; it must outlive the
// H5::H5File (the driver reports into it until the file is closed).
struct WriteFailure {
  int error = 0;  // errno of the first failed write, truncate or close; 0 when none
  bool failed() const { return error != 0; }
  // e.g. "no space left on device".
  std::string describe() const;
};

// A file access property list that selects the driver and makes it report into `failure`.
H5::FileAccPropList write_access(WriteFailure* failure);

// After a failure, a pace::Error naming `path`, e.g. "store.h5: no space left on device: the
// store was not written (a previous file under this name is unchanged)". `what`: "the store".
void throw_if_failed(const WriteFailure& failure, const std::string& path, const std::string& what);

}  // namespace pace::hdf5
