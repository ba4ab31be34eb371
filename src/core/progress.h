#pragma once
// A progress bar with rate and ETA on stderr. It redraws at most a few times a second and
// only when stderr is a terminal; otherwise it prints a line every 10% so logs stay short.
#include <chrono>
#include <cstdint>
#include <string>

namespace pace {

class ProgressBar {
 public:
  ProgressBar(std::string label, int64_t total, bool enabled = true);
  ~ProgressBar();
  void advance(int64_t steps = 1);
  void set_postfix(std::string postfix);  // e.g. "loss 0.123"
  void finish();

 private:
  void draw(bool final_draw);
  std::string label_;
  int64_t total_;
  int64_t done_ = 0;
  bool enabled_;
  bool is_tty_;
  bool finished_ = false;
  int last_decile_ = -1;
  std::string postfix_;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
};

std::string format_duration(double seconds);

}  // namespace pace
