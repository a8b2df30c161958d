// `facemvs batch`: one pipeline run per capture folder, spread by a scheduler (threads on this
// machine, or a Slurm job array); a failed capture is recorded and never stops the others.
// OUT/summary.csv, OUT/summary.json and OUT/summary.html list them all.
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "facemvs/pipeline/run.h"

namespace facemvs {

struct SlurmOptions {
  std::string partition;  // empty: the cluster's default
  int max_parallel = 0;   // tasks of the array running at once (sbatch --array=...%N); 0: any
  int cpus_per_task = 1;
};

struct BatchOptions {
  std::string captures_dir;  // each sub-folder is a capture: photos in it or in its images/
  std::string out_dir;       // OUT/NAME is each capture's workspace
  std::string scheduler = "local";  // local | slurm
  int jobs = 1;                     // local: captures run at the same time
  SlurmOptions slurm;
  bool wait = true;  // false: return once submitted (`batch --collect OUT` later)
  // Run only the captures without a finished result (never run, failed or cancelled).
  bool resume = false;
  // Applied to every capture; images_dir, workspace and (when the capture holds a sparse/
  // model) cameras_from / import_path are set per capture. run.cameras_from may name a rig
  // (an earlier workspace or a COLMAP model) whose fixed cameras every capture reuses.
  RunOptions run;
  void Check() const;
};

struct BatchEntry {
  std::string name;
  // ok | failed | cancelled (the scheduler stopped it) | pending | running (not finished yet)
  std::string status;
  std::string error;  // one sentence when not ok
  double seconds = 0;
  // Held-out figures as eval reports them: over the evaluation masks, misses counted; the
  // masks' covered fraction; PSNR on the covered pixels only.
  double psnr = 0, ssim = 0, coverage = 0, psnr_covered = 0, accuracy_median_mm = 0;
  bool has_images = false, has_geometry = false;
  int views_registered = 0, views_held_out = 0;
  std::string thumbnail;  // relative to OUT; empty when the run made no mesh
  // The scheduler's view of the task: Slurm's job id (ARRAY_TASK) and state.
  std::string job_id, job_state;
  nlohmann::json ToJson() const;
  static BatchEntry FromJson(const nlohmann::json& j);
};

// The batch as submitted: what every task needs to run its capture, kept in OUT/batch.json.
struct BatchPlan {
  std::string captures_dir, out_dir;  // absolute
  std::vector<std::string> names;     // capture folders, sorted; a task is an index into it
  std::string scheduler;
  RunOptions run;  // the options every capture shares
  struct Job {
    std::string id;            // the scheduler's id (Slurm: the array job id)
    std::vector<int> indices;  // the captures it runs
  };
  std::vector<Job> jobs;  // in submission order; a resumed capture's latest job counts
  nlohmann::json ToJson() const;
  static BatchPlan FromJson(const nlohmann::json& j);
  static BatchPlan Read(const std::string& out_dir);
  void Write() const;
  // The job that ran (or runs) capture `index` last, or null.
  const Job* JobOf(int index) const;
};

// What a scheduler knows of one task.
struct TaskState {
  std::string job_id;  // e.g. 1234_5
  std::string state;   // PENDING, RUNNING, COMPLETED, FAILED, CANCELLED, TIMEOUT, ...
  int exit_code = 0;
  bool Finished() const { return state != "PENDING" && state != "RUNNING" && !state.empty(); }
};

// Where captures run. Local runs them on this machine's threads; another engine (Slurm, or
// one to come) submits them elsewhere and is asked for their states.
class BatchScheduler {
 public:
  virtual ~BatchScheduler() = default;
  virtual std::string Name() const = 0;
  // Starts the plan's captures `indices`; returns the job id ("" when they already ran).
  virtual std::string Submit(const BatchPlan& plan, const std::vector<int>& indices) = 0;
  // The states of the job's tasks by capture index (empty for local runs).
  virtual std::map<int, TaskState> Query(const BatchPlan& plan, const BatchPlan::Job& job) = 0;
};

std::unique_ptr<BatchScheduler> MakeBatchScheduler(const BatchOptions& options);

// Runs (or submits) the batch; with wait, returns every capture's final entry.
std::vector<BatchEntry> RunBatch(const BatchOptions& options);

// Reads OUT/batch.json, each capture's result and the scheduler's states, and (re)writes
// the summaries; `wait` first waits until no task is pending or running.
std::vector<BatchEntry> CollectBatch(const std::string& out_dir, bool wait = false);

// One capture of a batch, as a scheduler's task runs it: OUT/NAME/batch_entry.json. Returns
// its entry.
BatchEntry RunBatchTask(const std::string& out_dir, int index);

// The summary of one capture as the local scheduler records it.
BatchEntry RunBatchCapture(const BatchPlan& plan, const std::string& name);

}  // namespace facemvs
