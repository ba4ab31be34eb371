#pragma once
// One exception type for the whole project. It carries where the problem is (file,
// episode, key) so that the CLI can print one line that names it.
#include <stdexcept>
#include <string>

namespace pace {

struct ErrorContext {
  std::string file;     // path of the file involved, if any
  std::string episode;  // demo name, e.g. "demo_3", if any
  std::string key;      // dataset / attribute / config key, if any
};

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message, ErrorContext context = {});
  const ErrorContext& context() const { return context_; }
  const std::string& message() const { return message_; }

 private:
  static std::string format(const std::string& message, const ErrorContext& context);
  std::string message_;
  ErrorContext context_;
};

}  // namespace pace
