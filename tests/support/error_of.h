#pragma once
// The message of the pace::Error that `f` throws, or "" when it throws none: tests compare
// the whole one-line message a user would read.
#include <string>

#include "core/error.h"

namespace pace::testing_support {

template <class F>
std::string error_of(F f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace pace::testing_support
