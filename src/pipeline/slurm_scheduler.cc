// Slurm: one job array per submission (a task per capture), states from squeue while the
// tasks live and from sacct afterwards.
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>

#include "batch_internal.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/process.h"

namespace facemvs {
namespace batch_internal {
namespace {

std::string ShellQuote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

// Runs a Slurm client; its stdout, or throws with its stderr's first line.
std::string SlurmCommand(const std::vector<std::string>& argv, const std::string& scratch_dir,
                         bool throw_on_failure = true, int* status_out = nullptr) {
  if (FindOnPath(argv[0]).empty()) {
    ThrowError("batch: '", argv[0],
               "' is not on PATH; --scheduler slurm needs the Slurm client "
               "commands (Debian's slurm-client) and a cluster to submit to.");
  }
  // Without its slurm.conf a Slurm client retries for a minute before it fails.
  const char* conf = std::getenv("SLURM_CONF");
  if (conf != nullptr && *conf != '\0' && !FileExists(conf)) {
    ThrowError("batch: SLURM_CONF names '", conf,
               "', which does not exist; point it at the cluster's slurm.conf, or unset it.");
  }
  ProcessOptions p;
  p.stdout_path = JoinPath(scratch_dir, argv[0] + ".out");
  p.log_path = JoinPath(scratch_dir, argv[0] + ".err");
  std::error_code ec;
  std::filesystem::remove(p.log_path, ec);
  const int status = RunProcess(argv, p);
  if (status_out) *status_out = status;
  const std::string out = FileExists(p.stdout_path) ? ReadFileToString(p.stdout_path) : "";
  if (status != 0 && throw_on_failure) {
    std::string err = FileExists(p.log_path) ? ReadFileToString(p.log_path) : "";
    const size_t nl = err.find('\n');
    if (nl != std::string::npos) err = err.substr(0, nl);
    ThrowError("batch: '", argv[0], "' failed (exit ", status, ": ",
               err.empty() ? std::string("no message") : err,
               "); check that the Slurm cluster answers 'sinfo' (SLURM_CONF names its "
               "slurm.conf).");
  }
  return out;
}

class SlurmScheduler : public BatchScheduler {
 public:
  explicit SlurmScheduler(const SlurmOptions& o) : o_(o) {}
  std::string Name() const override { return "slurm"; }

  std::string Submit(const BatchPlan& plan, const std::vector<int>& indices) override {
    if (plan.run.executable.empty() || !FileExists(plan.run.executable)) {
      ThrowError("batch: --scheduler slurm needs the facemvs program the tasks run (not found: '",
                 plan.run.executable, "').");
    }
    const std::string dir = JoinPath(plan.out_dir, "slurm");
    CreateDirs(dir);
    std::string array;
    for (int i : indices) array += (array.empty() ? "" : ",") + std::to_string(i);
    if (o_.max_parallel > 0) array += "%" + std::to_string(o_.max_parallel);
    // The task runs its capture as `facemvs run` would, with the batch's options from
    // OUT/batch.json, and records the result beside its workspace.
    const std::string script = JoinPath(dir, "task.sh");
    WriteFileAtomic(script, "#!/bin/sh\n# One capture of a facemvs batch per array task.\nexec " +
                                ShellQuote(plan.run.executable) + " batch-task " +
                                ShellQuote(plan.out_dir) + " \"$SLURM_ARRAY_TASK_ID\"\n");
    std::vector<std::string> argv = {"sbatch",
                                     "--parsable",
                                     "--job-name=facemvs-batch",
                                     "--array=" + array,
                                     "--cpus-per-task=" + std::to_string(o_.cpus_per_task),
                                     "--output=" + JoinPath(dir, "%A_%a.log"),
                                     "--chdir=" + plan.out_dir};
    if (!o_.partition.empty()) argv.push_back("--partition=" + o_.partition);
    argv.push_back(script);
    std::string id = SlurmCommand(argv, dir);
    id = id.substr(0, id.find_first_of(";\n"));
    if (id.empty() || id.find_first_not_of("0123456789") != std::string::npos) {
      ThrowError("batch: sbatch gave no job id ('", id, "').");
    }
    return id;
  }

  std::map<int, TaskState> Query(const BatchPlan& plan, const BatchPlan::Job& job) override {
    const std::string dir = JoinPath(plan.out_dir, "slurm");
    CreateDirs(dir);
    // squeue knows every task, finished ones too, for MinJobAge (300 s by default) after
    // they end.
    std::map<int, TaskState> states = ParseSqueue(
        SlurmCommand({"squeue", "-h", "-r", "-t", "all", "-j", job.id, "-o", "%i|%T|%A"}, dir,
                     false),
        job.id);
    // Older tasks from the job completion records, which know them by their own job id
    // alone: each task recorded it when it started.
    std::map<std::string, int> by_raw;
    for (int i : job.indices) {
      if (states.count(i)) continue;
      const std::string marker = JoinPath(JoinPath(plan.out_dir, plan.names[i]), kBatchTaskFile);
      if (!FileExists(marker)) continue;
      const nlohmann::json m = nlohmann::json::parse(ReadFileToString(marker), nullptr, false);
      if (m.is_discarded() || m.value("array_job_id", "") != job.id) continue;
      by_raw[m.value("slurm_job_id", "")] = i;
    }
    by_raw.erase("");
    if (!by_raw.empty()) {
      std::string ids;
      for (const auto& [raw, i] : by_raw) ids += (ids.empty() ? "" : ",") + raw;
      int status = 0;
      const std::string text =
          SlurmCommand({"sacct", "-c", "-n", "-P", "-j", ids, "-o", "JobID,State,ExitCode"}, dir,
                       false, &status);
      if (status != 0) LogDebug("batch: sacct -c failed; older task states are unknown");
      for (const auto& [raw, st] : ParseSacctRaw(text)) {
        const auto it = by_raw.find(raw);
        if (it == by_raw.end()) continue;
        TaskState t = st;
        t.job_id = StrCat(job.id, "_", it->second);
        states[it->second] = t;
      }
    }
    return states;
  }

 private:
  SlurmOptions o_;
};

// "ID_INDEX" -> INDEX for this job, -1 otherwise.
int TaskIndex(const std::string& field, const std::string& job_id) {
  const std::string prefix = job_id + "_";
  if (field.rfind(prefix, 0) != 0) return -1;
  const std::string rest = field.substr(prefix.size());
  if (rest.empty() || rest.find_first_not_of("0123456789") != std::string::npos) return -1;
  return std::stoi(rest);
}

std::vector<std::string> Split(const std::string& line, char sep) {
  std::vector<std::string> out;
  std::stringstream in(line);
  for (std::string f; std::getline(in, f, sep);) out.push_back(f);
  return out;
}

// Slurm's state words; "CANCELLED by 0" keeps its first word.
std::string StateWord(const std::string& s) {
  const size_t sp = s.find(' ');
  return sp == std::string::npos ? s : s.substr(0, sp);
}

}  // namespace

std::unique_ptr<BatchScheduler> MakeSlurmScheduler(const SlurmOptions& options) {
  return std::make_unique<SlurmScheduler>(options);
}

std::map<int, TaskState> ParseSqueue(const std::string& text, const std::string& job_id) {
  std::map<int, TaskState> out;
  std::stringstream in(text);
  for (std::string line; std::getline(in, line);) {
    const auto f = Split(line, '|');
    if (f.size() < 2) continue;
    const int i = TaskIndex(f[0], job_id);
    if (i < 0) continue;
    TaskState st;
    st.job_id = f[0];
    st.state = StateWord(f[1]);
    // squeue's passing states: CONFIGURING and COMPLETING are still running; a held or
    // requeued task is still pending.
    if (st.state == "CONFIGURING" || st.state == "COMPLETING" || st.state == "SUSPENDED") {
      st.state = "RUNNING";
    } else if (st.state == "REQUEUED" || st.state == "RESIZING") {
      st.state = "PENDING";
    }
    out[i] = st;
  }
  return out;
}

std::map<std::string, TaskState> ParseSacctRaw(const std::string& text) {
  std::map<std::string, TaskState> out;
  std::stringstream in(text);
  for (std::string line; std::getline(in, line);) {
    const auto f = Split(line, '|');
    if (f.size() < 2 || f[0].empty() || f[0].find_first_not_of("0123456789") != std::string::npos) {
      continue;  // steps (ID.batch) and headers
    }
    TaskState st;
    st.job_id = f[0];
    st.state = StateWord(f[1]);
    if (f.size() >= 3) {
      const auto code = Split(f[2], ':');
      try {
        if (!code.empty() && !code[0].empty()) st.exit_code = std::stoi(code[0]);
      } catch (const std::exception&) {
      }
    }
    out[f[0]] = st;
  }
  return out;
}

}  // namespace batch_internal
}  // namespace facemvs
