#include "facemvs/core/run_record.h"

#include <sys/resource.h>

#include <algorithm>
#include <ctime>

#include "facemvs/core/file_util.h"

namespace facemvs {

double PeakMemoryMiB() {
  rusage self{}, children{};
  getrusage(RUSAGE_SELF, &self);
  getrusage(RUSAGE_CHILDREN, &children);
  return std::max(self.ru_maxrss, children.ru_maxrss) / 1024.0;  // KiB on Linux
}

double ProcessCpuSeconds() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_utime.tv_sec + usage.ru_utime.tv_usec * 1e-6 + usage.ru_stime.tv_sec +
         usage.ru_stime.tv_usec * 1e-6;
}

StageTimer::StageTimer(std::string name)
    : name_(std::move(name)),
      start_(std::chrono::steady_clock::now()),
      cpu_start_(ProcessCpuSeconds()) {}

nlohmann::json StageTimer::Stop() const {
  const double wall =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  return {{"name", name_},
          {"wall_s", wall},
          {"cpu_s", ProcessCpuSeconds() - cpu_start_},
          {"peak_memory_mib", PeakMemoryMiB()}};
}

void AppendRunRecord(const std::string& dir, const nlohmann::json& versions,
                     const nlohmann::json& options, nlohmann::json stage) {
  const std::string path = JoinPath(dir, "run.json");
  nlohmann::json record = nlohmann::json::object();
  if (FileExists(path)) {
    try {
      record = nlohmann::json::parse(ReadFileToString(path));
    } catch (const std::exception&) {
      record = nlohmann::json::object();  // a damaged record is replaced, not trusted
    }
  }
  record["versions"] = versions;
  std::time_t now = std::time(nullptr);
  char stamp[32];
  std::strftime(stamp, sizeof(stamp), "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  stage["finished_at"] = stamp;
  stage["options"] = options;
  if (!record.contains("stages") || !record["stages"].is_array()) {
    record["stages"] = nlohmann::json::array();
  }
  record["stages"].push_back(stage);
  WriteFileAtomic(path, record.dump(2) + "\n");
}

}  // namespace facemvs
