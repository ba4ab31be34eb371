#include "core/progress.h"

#include <unistd.h>

#include <cstdio>

namespace pace {

std::string format_duration(double seconds) {
  if (seconds < 0) seconds = 0;
  int64_t s = static_cast<int64_t>(seconds + 0.5);
  char buffer[32];
  if (s >= 3600) {
    std::snprintf(buffer, sizeof buffer, "%lldh%02lldm", static_cast<long long>(s / 3600),
                  static_cast<long long>((s % 3600) / 60));
  } else {
    std::snprintf(buffer, sizeof buffer, "%02lld:%02lld", static_cast<long long>(s / 60),
                  static_cast<long long>(s % 60));
  }
  return buffer;
}

ProgressBar::ProgressBar(std::string label, int64_t total, bool enabled)
    : label_(std::move(label)),
      total_(total > 0 ? total : 1),
      enabled_(enabled),
      is_tty_(::isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_) {}

ProgressBar::~ProgressBar() {
  if (!finished_) finish();
}

void ProgressBar::advance(int64_t steps) {
  done_ += steps;
  if (done_ > total_) done_ = total_;
  draw(false);
}

void ProgressBar::set_postfix(std::string postfix) { postfix_ = std::move(postfix); }

void ProgressBar::finish() {
  if (finished_) return;
  finished_ = true;
  draw(true);
}

void ProgressBar::draw(bool final_draw) {
  if (!enabled_) return;
  auto now = std::chrono::steady_clock::now();
  double elapsed = std::chrono::duration<double>(now - start_).count();
  double fraction = static_cast<double>(done_) / static_cast<double>(total_);
  double rate = elapsed > 0 ? done_ / elapsed : 0.0;
  double eta = rate > 0 ? (total_ - done_) / rate : 0.0;
  if (is_tty_) {
    if (!final_draw && std::chrono::duration<double>(now - last_draw_).count() < 0.2) return;
    last_draw_ = now;
    const int width = 28;
    int filled = static_cast<int>(fraction * width);
    std::string bar(filled, '#');
    bar += std::string(width - filled, '.');
    std::fprintf(stderr, "\r%s [%s] %lld/%lld %.1f/s elapsed %s eta %s %s\033[K", label_.c_str(),
                 bar.c_str(), static_cast<long long>(done_), static_cast<long long>(total_), rate,
                 format_duration(elapsed).c_str(), format_duration(eta).c_str(), postfix_.c_str());
    if (final_draw) std::fprintf(stderr, "\n");
  } else {
    int decile = static_cast<int>(fraction * 10);
    if (decile == last_decile_ && !final_draw) return;
    if (final_draw && decile == last_decile_ && done_ != total_) return;
    last_decile_ = decile;
    std::fprintf(stderr, "%s %3.0f%% %lld/%lld elapsed %s eta %s %s\n", label_.c_str(), fraction * 100,
                 static_cast<long long>(done_), static_cast<long long>(total_),
                 format_duration(elapsed).c_str(), format_duration(eta).c_str(), postfix_.c_str());
  }
  std::fflush(stderr);
}

}  // namespace pace
