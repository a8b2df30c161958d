// A batch through a real Slurm cluster on this machine (scripts/slurm_test_cluster.sh: its own
// munged, slurmctld and slurmd on 127.0.0.1): six captures, one broken, one cancelled with
// scancel while it runs; then --resume reruns exactly those two.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <thread>

#include "cli_util.h"
#include "facemvs/core/file_util.h"
#include "facemvs/pipeline/batch.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

const std::string kCluster = std::string(FACEMVS_SOURCE_DIR) + "/scripts/slurm_test_cluster.sh";

// Starts the cluster; stops it (and everything it ran) when the test ends.
class Cluster {
 public:
  Cluster() {
    const Result r = RunCommand(Quote(kCluster) + " start");
    status_ = r.exit_code;
    const std::string prefix = "export SLURM_CONF=";
    const size_t at = r.out.find(prefix);
    if (status_ != 0 || at == std::string::npos) {
      error_ = r.err;
      return;
    }
    conf_ = r.out.substr(at + prefix.size());
    conf_ = conf_.substr(0, conf_.find_first_of("\r\n"));
    ::setenv("SLURM_CONF", conf_.c_str(), 1);
  }
  ~Cluster() {
    if (!conf_.empty()) RunCommand(Quote(kCluster) + " stop " + Quote(ParentPath(conf_)));
    ::unsetenv("SLURM_CONF");
  }
  int status() const { return status_; }
  bool up() const { return !conf_.empty(); }
  const std::string& error() const { return error_; }

 private:
  int status_ = -1;
  std::string conf_, error_;
};

const BatchEntry& Find(const std::vector<BatchEntry>& entries, const std::string& name) {
  for (const auto& e : entries) {
    if (e.name == name) return e;
  }
  ADD_FAILURE() << "no entry " << name;
  static BatchEntry none;
  return none;
}

TEST(SlurmBatch, SixCapturesOneBrokenOneCancelledThenResume) {
  Cluster cluster;
  if (cluster.status() == 77)
    GTEST_SKIP() << "Slurm is not installed (scripts/setup.sh installs it)";
  ASSERT_TRUE(cluster.up()) << "the test cluster did not start:\n" << cluster.error();

  const fs::path dir = fs::temp_directory_path() / "slurm_batch";
  fs::remove_all(dir);
  const std::vector<std::string> heads = {"a_head", "b_head", "d_cancelled", "e_head", "f_head"};
  for (size_t i = 0; i < heads.size(); ++i) {
    SynthOptions s;
    s.out_dir = (dir / "captures" / heads[i]).string();
    s.views = 10;
    s.width = 320, s.height = 240;
    s.calibration_views = 0;
    s.seed = static_cast<uint32_t>(i + 1);
    RunSynth(s, MakeBuiltinSubject());
  }
  // A capture whose photos are not photos.
  fs::create_directories(dir / "captures/c_broken/images");
  for (const char* name : {"a.jpg", "b.jpg", "c.jpg"}) {
    WriteFileAtomic((dir / "captures/c_broken/images" / name).string(), "not a JPEG\n");
  }
  const std::string captures = (dir / "captures").string(), out = (dir / "out").string();
  const std::string common =
      Quote(captures) + " --out " + Quote(out) + " --scheduler slurm --no-model --holdout 4";

  // Submitted, not waited for.
  Result r = Facemvs("batch " + common + " --max-parallel 2 --no-wait");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("batch --collect"), std::string::npos) << r.out;
  const BatchPlan plan = BatchPlan::Read(out);
  ASSERT_EQ(plan.jobs.size(), 1u);
  ASSERT_EQ(plan.names.size(), 6u);
  const std::string job = plan.jobs[0].id;
  // Resuming while tasks are queued would run them twice: refused.
  const Result early = Facemvs("-q batch " + common + " --resume");
  ExpectOneSentence(early, "before --resume");
  EXPECT_EQ(BatchPlan::Read(out).jobs.size(), 1u);
  const int cancelled_index = 3;  // d_cancelled (sorted names)
  ASSERT_EQ(plan.names[cancelled_index], "d_cancelled");

  // Cancelled while it runs.
  bool cancelled = false;
  for (int t = 0; t < 600 && !cancelled; ++t) {
    const std::vector<BatchEntry> now = CollectBatch(out);
    if (Find(now, "d_cancelled").status == "running") {
      const Result c = RunCommand("scancel " + job + "_" + std::to_string(cancelled_index));
      ASSERT_EQ(c.exit_code, 0) << c.err;
      cancelled = true;
    } else {
      ASSERT_NE(Find(now, "d_cancelled").status, "ok") << "finished before it could be cancelled";
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
    }
  }
  ASSERT_TRUE(cancelled);

  std::vector<BatchEntry> entries = CollectBatch(out, /*wait=*/true);
  ASSERT_EQ(entries.size(), 6u);
  for (const BatchEntry& e : entries) {
    std::printf("%-12s %-9s %-10s %-10s %6.1f s  %s\n", e.name.c_str(), e.status.c_str(),
                e.job_id.c_str(), e.job_state.c_str(), e.seconds, e.error.c_str());
  }
  for (const char* name : {"a_head", "b_head", "e_head", "f_head"}) {
    const BatchEntry& e = Find(entries, name);
    EXPECT_EQ(e.status, "ok") << name << ": " << e.error;
    EXPECT_EQ(e.job_state, "COMPLETED") << name;
    EXPECT_EQ(e.job_id.rfind(job + "_", 0), 0u) << e.job_id;
    // Each task really ran the pipeline: true cameras, 2 of 10 views held out, a measured
    // mesh (measured: 0.26-0.30 mm, 36-37 dB on the covered pixels of 320x240 photos).
    EXPECT_EQ(e.views_registered, 10) << name;
    EXPECT_EQ(e.views_held_out, 2) << name;
    EXPECT_TRUE(e.has_geometry && e.has_images) << name;
    EXPECT_LE(e.accuracy_median_mm, 0.5) << name;
    EXPECT_GE(e.psnr_covered, 30.0) << name;
    EXPECT_FALSE(e.thumbnail.empty()) << name;
    EXPECT_TRUE(FileExists((dir / "out" / e.thumbnail).string())) << name;
  }
  const BatchEntry& broken = Find(entries, "c_broken");
  EXPECT_EQ(broken.status, "failed");
  EXPECT_EQ(broken.job_state, "FAILED");
  EXPECT_NE(broken.error.find("a.jpg"), std::string::npos) << broken.error;
  const BatchEntry& stopped = Find(entries, "d_cancelled");
  EXPECT_EQ(stopped.status, "cancelled");
  EXPECT_EQ(stopped.job_state, "CANCELLED");
  EXPECT_NE(stopped.error.find("--resume"), std::string::npos);

  // The summaries: one row per capture with the Slurm job and state.
  const std::string csv = ReadFileToString(out + "/summary.csv");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 7) << csv;
  EXPECT_NE(csv.find("\"d_cancelled\",cancelled,"), std::string::npos) << csv;
  EXPECT_NE(csv.find("slurm," + job + "_3,CANCELLED"), std::string::npos) << csv;
  const std::string html = ReadFileToString(out + "/summary.html");
  size_t rows = 0;
  for (size_t p = html.find("<tr class="); p != std::string::npos;
       p = html.find("<tr class=", p + 1)) {
    ++rows;
  }
  EXPECT_EQ(rows, 6u);
  EXPECT_NE(html.find("thumbnails/a_head.jpg"), std::string::npos);
  EXPECT_NE(html.find("<tr class=\"cancelled\">"), std::string::npos);

  // --collect reads the same states again from the cluster.
  r = Facemvs("batch --collect " + Quote(out));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("2 failed or cancelled"), std::string::npos) << r.out;

  // --resume: only the broken and the cancelled capture run again (the broken one still fails).
  r = Facemvs("batch " + common + " --resume");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  const BatchPlan resumed = BatchPlan::Read(out);
  ASSERT_EQ(resumed.jobs.size(), 2u);
  EXPECT_EQ(resumed.jobs[1].indices, (std::vector<int>{2, 3}));  // c_broken, d_cancelled
  entries = CollectBatch(out);
  EXPECT_EQ(Find(entries, "d_cancelled").status, "ok");
  EXPECT_EQ(Find(entries, "d_cancelled").job_id, resumed.jobs[1].id + "_3");
  EXPECT_EQ(Find(entries, "c_broken").status, "failed");
  EXPECT_EQ(Find(entries, "a_head").job_id, job + "_0");  // not rerun
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
