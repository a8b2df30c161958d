// Pieces of the batch shared by its schedulers and tested on their own.
#pragma once

#include <map>
#include <memory>
#include <string>

#include "facemvs/pipeline/batch.h"

namespace facemvs {
namespace batch_internal {

std::unique_ptr<BatchScheduler> MakeSlurmScheduler(const SlurmOptions& options);

// What a Slurm task records when it starts (its own job id, which the job completion records
// use instead of ARRAY_TASK): OUT/NAME/batch_task.json.
constexpr const char* kBatchTaskFile = "batch_task.json";

// `squeue -h -r -t all -j ID -o %i|%T|%A` lines: task states by array index (an array job's
// tasks read ID_INDEX).
std::map<int, TaskState> ParseSqueue(const std::string& text, const std::string& job_id);
// `sacct -c -n -P -j RAW,... -o JobID,State,ExitCode` lines: states by raw job id.
std::map<std::string, TaskState> ParseSacctRaw(const std::string& text);

// A capture's final status from its recorded result (when the task wrote one) and what the
// scheduler says of its task: a cancelled task is cancelled whatever it wrote, a task that
// died without a result gets the reason in one sentence.
void Resolve(const BatchPlan& plan, const BatchPlan::Job* job, const TaskState& state,
             bool has_entry, BatchEntry* entry);

}  // namespace batch_internal
}  // namespace facemvs
