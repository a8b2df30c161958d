// Progress of a long stage: a bar with count, rate and ETA on a terminal, plain periodic
// lines in logs. Thread-safe Tick().
#pragma once

#include <atomic>
#include <chrono>
#include <cstddef>
#include <mutex>
#include <string>

namespace facemvs {

class Progress {
 public:
  Progress(std::string label, size_t total);
  ~Progress();
  void Tick(size_t n = 1);
  void Finish();

 private:
  void Print(bool final);
  std::string label_;
  size_t total_;
  std::atomic<size_t> done_{0};
  std::chrono::steady_clock::time_point start_, last_print_;
  bool tty_;
  bool finished_ = false;
  std::mutex mutex_;
};

}  // namespace facemvs
