// The ranks of a multi-process loop sharing one run folder: see rank_sync.h.
#include "loop/rank_sync.h"

#include <exception>
#include <filesystem>
#include <vector>

#include "core/error.h"
#include "dist/process_group.h"

namespace pace::loop {

namespace {

// An Error's message and context as one string (fields split by '\0'), for the other ranks.
std::string pack(const Error& e) {
  const ErrorContext& c = e.context();
  return e.message() + '\0' + c.file + '\0' + c.episode + '\0' + c.key;
}

Error unpack(const std::string& packed) {
  std::string fields[4];
  size_t field = 0;
  for (char ch : packed) {
    if (ch == '\0' && field < 3) {
      ++field;
    } else {
      fields[field] += ch;
    }
  }
  return Error(fields[0], {fields[1], fields[2], fields[3]});
}

}  // namespace

bool RankSync::writes() const { return !group_ || group_->is_root(); }

bool RankSync::exists(const std::string& path) const {
  if (!group_) return std::filesystem::exists(path);
  group_->wait_for_all("checking " + path);
  std::string answer = group_->is_root() ? (std::filesystem::exists(path) ? "1" : "0") : "";
  group_->broadcast_bytes(answer, 0, "checking " + path);
  return answer == "1";
}

void RankSync::on_root(const std::string& what, const std::function<void()>& work) const {
  if (!group_) {
    work();
    return;
  }
  std::exception_ptr failure;
  std::string message;
  if (group_->is_root()) {
    try {
      work();
    } catch (const Error& e) {
      failure = std::current_exception();
      message = pack(e);
    } catch (const std::exception& e) {
      failure = std::current_exception();
      message = pack(Error(e.what()));
    }
  }
  group_->wait_for_all(what);
  group_->broadcast_bytes(message, 0, what);
  if (failure) std::rethrow_exception(failure);
  if (!message.empty()) throw unpack(message);
}

void RankSync::wait(const std::string& what) const {
  if (group_) group_->wait_for_all(what);
}

void RankSync::require_same_options(const std::string& mine, const std::string& what, const std::string& file) const {
  if (!group_) return;
  const std::vector<std::string> all = group_->all_gather_bytes(mine, "comparing the ranks' " + what + " options");
  for (size_t r = 1; r < all.size(); ++r) {
    if (all[r] != all[0]) {
      throw Error("the ranks were started with different " + what + " options: rank 0 has " + all[0] + "; rank " +
                      std::to_string(r) + " has " + all[r],
                  {file, "", ""});
    }
  }
}

}  // namespace pace::loop
