#include "core/error.h"

namespace pace {

Error::Error(const std::string& message, ErrorContext context)
    : std::runtime_error(format(message, context)), message_(message), context_(std::move(context)) {}

std::string Error::format(const std::string& message, const ErrorContext& context) {
  std::string where;
  auto add = [&where](const std::string& part) {
    if (part.empty()) return;
    where += where.empty() ? part : ":" + part;
  };
  add(context.file);
  add(context.episode);
  add(context.key);
  return where.empty() ? message : where + ": " + message;
}

}  // namespace pace
