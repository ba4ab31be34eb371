#pragma once
// Runs a piece of work in a forked child process with a time and memory limit, so that a
// library that cannot be made safe on hostile input (libhdf5 on corrupt metadata segfaults,
// loops or allocates without bound) cannot take the program down with it. The parent learns
// whether the work finished, threw a pace::Error (passed back with its context), died by a
// signal, or ran out of time (then it is killed).
//
// The child ends with _exit(): no atexit handler, static destructor or library shutdown of
// the parent's copy runs there (HDF5's would flush the parent's open files from the child).
// The work must not log or touch state other threads of the parent may hold locks on.
#include <cstdint>
#include <functional>
#include <string>

#include "core/error.h"

namespace pace {

struct ChildLimits {
  double timeout_s = 30.0;
  // Address space the child may add to the parent's, so that a runaway allocation fails
  // (std::bad_alloc, or an error inside the library) instead of waking the OOM killer.
  int64_t extra_address_space_bytes = int64_t{4} << 30;
};

struct ChildOutcome {
  enum class Status { kOk, kError, kCrashed, kTimedOut };
  Status status = Status::kOk;
  int signal = 0;        // kCrashed: the signal that ended the child
  std::string message;   // kError: the child's pace::Error (or other exception) message
  ErrorContext context;  // kError: its context
};

ChildOutcome run_in_child(const std::function<void()>& work, const ChildLimits& limits = {});

}  // namespace pace
