#include "facemvs/core/progress.h"

#include <unistd.h>

#include <cstdio>

#include "facemvs/core/logging.h"

namespace facemvs {

Progress::Progress(std::string label, size_t total)
    : label_(std::move(label)),
      total_(total),
      start_(std::chrono::steady_clock::now()),
      last_print_(start_),
      tty_(::isatty(STDERR_FILENO) != 0) {}

Progress::~Progress() { Finish(); }

void Progress::Tick(size_t n) {
  done_ += n;
  const auto now = std::chrono::steady_clock::now();
  std::unique_lock<std::mutex> lock(mutex_, std::try_to_lock);
  if (!lock.owns_lock() || finished_) return;
  const double since = std::chrono::duration<double>(now - last_print_).count();
  if ((tty_ && since > 0.2) || (!tty_ && since > 5.0)) {
    last_print_ = now;
    Print(false);
  }
}

void Progress::Finish() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (finished_) return;
  finished_ = true;
  if (GetLogLevel() <= LogLevel::kInfo) Print(true);
}

void Progress::Print(bool final) {
  if (GetLogLevel() > LogLevel::kInfo) return;
  const size_t done = std::min(done_.load(), total_);
  const double elapsed =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double rate = elapsed > 0 ? done / elapsed : 0;
  const double eta = rate > 0 ? (total_ - done) / rate : 0;
  const double fraction = total_ ? static_cast<double>(done) / total_ : 1.0;
  if (tty_) {
    const int width = 30;
    const int filled = static_cast<int>(fraction * width);
    std::string bar(filled, '#');
    bar.resize(width, '.');
    std::fprintf(stderr, "\r%-12s [%s] %zu/%zu %.1f/s ETA %.0fs   %s", label_.c_str(), bar.c_str(),
                 done, total_, rate, eta, final ? "\n" : "");
  } else {
    std::fprintf(stderr, "[facemvs info] %s: %zu/%zu (%.0f%%) %.1f/s %s %.0fs\n", label_.c_str(),
                 done, total_, 100 * fraction, rate, final ? "done in" : "ETA",
                 final ? elapsed : eta);
  }
  std::fflush(stderr);
}

}  // namespace facemvs
