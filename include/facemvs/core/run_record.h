// run.json: versions, options, per-stage wall time, CPU time and peak memory of every run
// in a workspace (entries accumulate across commands).
#pragma once

#include <chrono>
#include <nlohmann/json.hpp>
#include <string>

namespace facemvs {

// Peak resident memory so far, in MiB: of this process, or of the largest child it waited
// for (COLMAP, the mesh stage's own process) where that was larger.
double PeakMemoryMiB();
// CPU time (user + system) of this process so far, in seconds.
double ProcessCpuSeconds();

class StageTimer {
 public:
  explicit StageTimer(std::string name);
  // The stage's record: name, wall_s, cpu_s, peak_memory_mib.
  nlohmann::json Stop() const;
  const std::string& name() const { return name_; }

 private:
  std::string name_;
  std::chrono::steady_clock::time_point start_;
  double cpu_start_;
};

// Adds `stage` (with `options`) to DIR/run.json atomically, keeping earlier stages and
// `versions` up to date.
void AppendRunRecord(const std::string& dir, const nlohmann::json& versions,
                     const nlohmann::json& options, nlohmann::json stage);

}  // namespace facemvs
