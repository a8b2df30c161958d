#include "facemvs/core/logging.h"

#include <atomic>
#include <cstdio>
#include <mutex>

namespace facemvs {
namespace {
std::atomic<LogLevel> g_level{LogLevel::kInfo};
std::mutex g_mutex;
}  // namespace

void SetLogLevel(LogLevel level) { g_level = level; }
LogLevel GetLogLevel() { return g_level; }

void LogMessage(LogLevel level, const std::string& message) {
  if (level < g_level.load()) return;
  static const char* kNames[] = {"debug", "info", "warning", "error"};
  std::lock_guard<std::mutex> lock(g_mutex);
  std::fprintf(stderr, "[facemvs %s] %s\n", kNames[static_cast<int>(level)], message.c_str());
}

}  // namespace facemvs
