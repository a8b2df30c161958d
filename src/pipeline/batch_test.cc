// The batch's bookkeeping without running captures: Slurm's output read back, each capture's
// final status, the plan's round trip.
#include "facemvs/pipeline/batch.h"

#include <gtest/gtest.h>

#include "batch_internal.h"
#include "expect_error.h"

namespace facemvs {
namespace {

using batch_internal::ParseSacctRaw;
using batch_internal::ParseSqueue;
using batch_internal::Resolve;

TEST(Batch, ReadsSqueueAndSacct) {
  // squeue -h -r -t all -j 41 -o '%i|%T|%A': one line per task, finished ones too.
  const auto living = ParseSqueue(
      "41_3|PENDING|45\n41_2|RUNNING|44\n41_5|COMPLETING|47\n42_1|RUNNING|50\n41_0|FAILED|42\n",
      "41");
  ASSERT_EQ(living.size(), 4u);
  EXPECT_EQ(living.at(0).state, "FAILED");
  EXPECT_EQ(living.at(3).state, "PENDING");
  EXPECT_EQ(living.at(2).state, "RUNNING");
  EXPECT_EQ(living.at(5).state, "RUNNING");  // still finishing
  EXPECT_EQ(living.at(2).job_id, "41_2");
  // sacct -c -n -P -o JobID,State,ExitCode afterwards: raw job ids, steps skipped.
  const auto done = ParseSacctRaw(
      "43|COMPLETED|0:0\n44|FAILED|1:0\n44.batch|FAILED|1:0\n45|CANCELLED by 0|0:15\n"
      "46|TIMEOUT|0:0\n");
  ASSERT_EQ(done.size(), 4u);
  EXPECT_EQ(done.at("43").state, "COMPLETED");
  EXPECT_TRUE(done.at("43").Finished());
  EXPECT_EQ(done.at("44").state, "FAILED");
  EXPECT_EQ(done.at("44").exit_code, 1);
  EXPECT_EQ(done.at("45").state, "CANCELLED");
  EXPECT_EQ(done.at("46").state, "TIMEOUT");
  EXPECT_FALSE(living.at(3).Finished());
  EXPECT_TRUE(ParseSacctRaw("").empty());
}

TEST(Batch, ResolvesEachCapturesStatus) {
  BatchPlan plan;
  plan.out_dir = "/out";
  BatchPlan::Job job{"41", {0, 1, 2}};
  const auto resolve = [&](const std::string& state, bool has_entry, const std::string& status) {
    BatchEntry e;
    e.job_id = "41_1";
    e.status = status;
    TaskState st;
    st.state = state;
    st.exit_code = 1;
    Resolve(plan, &job, st, has_entry, &e);
    return e;
  };
  EXPECT_EQ(resolve("COMPLETED", true, "ok").status, "ok");
  EXPECT_EQ(resolve("FAILED", true, "failed").status, "failed");
  EXPECT_EQ(resolve("RUNNING", false, "").status, "running");
  EXPECT_EQ(resolve("PENDING", false, "").status, "pending");
  // A cancelled task is cancelled even when it got to write a result.
  EXPECT_EQ(resolve("CANCELLED", true, "failed").status, "cancelled");
  const BatchEntry timeout = resolve("TIMEOUT", false, "");
  EXPECT_EQ(timeout.status, "failed");
  EXPECT_NE(timeout.error.find("time limit"), std::string::npos);
  const BatchEntry died = resolve("FAILED", false, "");
  EXPECT_NE(died.error.find("/out/slurm/41_1.log"), std::string::npos) << died.error;
  BatchEntry never;
  Resolve(plan, nullptr, TaskState(), false, &never);
  EXPECT_EQ(never.status, "failed");
  EXPECT_NE(never.error.find("--resume"), std::string::npos);
}

TEST(Batch, PlanAndEntryRoundTrip) {
  BatchPlan plan;
  plan.captures_dir = "/c";
  plan.out_dir = "/o";
  plan.names = {"b", "a"};
  plan.scheduler = "slurm";
  plan.run.holdout = 4;
  plan.run.model_path = "none";
  plan.run.cameras_from = "/rig/ws";
  plan.run.max_image_size = 1200;
  plan.run.expression_change = 0;
  plan.run.min_expression_gain = 0.3;
  plan.jobs = {{"7", {0, 1}}, {"9", {1}}};
  const BatchPlan back = BatchPlan::FromJson(plan.ToJson());
  EXPECT_EQ(back.names, plan.names);
  EXPECT_EQ(back.run.holdout, 4);
  EXPECT_EQ(back.run.cameras_from, "/rig/ws");
  EXPECT_EQ(back.run.max_image_size, 1200);
  EXPECT_EQ(back.run.expression_change, 0);
  EXPECT_EQ(back.run.min_expression_gain, 0.3);
  ASSERT_NE(back.JobOf(1), nullptr);
  EXPECT_EQ(back.JobOf(1)->id, "9");  // the latest job of a resumed capture
  EXPECT_EQ(back.JobOf(0)->id, "7");
  EXPECT_EQ(back.JobOf(2), nullptr);
  BatchEntry e;
  e.name = "a";
  e.status = "ok";
  e.has_images = true;
  e.psnr = 27.5;
  e.coverage = 0.97;
  e.views_registered = 14;
  const BatchEntry f = BatchEntry::FromJson(e.ToJson());
  EXPECT_TRUE(f.has_images);
  EXPECT_FALSE(f.has_geometry);
  EXPECT_DOUBLE_EQ(f.psnr, 27.5);
  EXPECT_EQ(f.views_registered, 14);
}

TEST(Batch, BadOptions) {
  BatchOptions o;
  o.captures_dir = "/no/such/captures";
  o.out_dir = "/tmp/x";
  ExpectErrorContaining([&] { RunBatch(o); }, "does not exist");
  o.captures_dir = "/tmp";
  o.scheduler = "pbs";
  ExpectErrorContaining([&] { RunBatch(o); }, "local or slurm");
  o.scheduler = "local";
  o.wait = false;
  ExpectErrorContaining([&] { RunBatch(o); }, "--no-wait");
  o.wait = true;
  o.run.min_expression_gain = -0.5;
  ExpectErrorContaining([&] { RunBatch(o); }, "--min-expression-gain must be 0 to 1");
  o.run.min_expression_gain = RunOptions().min_expression_gain;
  o.run.cameras_from = "/no/such/rig";
  ExpectErrorContaining([&] { RunBatch(o); }, "rig");
  ExpectErrorContaining([&] { CollectBatch("/no/such/out"); }, "holds no batch");
}

}  // namespace
}  // namespace facemvs
