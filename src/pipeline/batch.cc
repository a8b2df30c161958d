#include "facemvs/pipeline/batch.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>
#include <thread>

#include "batch_internal.h"
#include "facemvs/core/camera_json.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/eval/report.h"
#include "facemvs/render/renderer.h"
#include "facemvs/sfm/sfm.h"
#include "facemvs/video/video_io.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

constexpr const char* kPlanFile = "batch.json";
constexpr const char* kEntryFile = "batch_entry.json";

std::string CsvField(const std::string& s) {
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

std::string EntryPath(const BatchPlan& plan, const std::string& name) {
  return JoinPath(JoinPath(plan.out_dir, name), kEntryFile);
}

// The shared run options a task needs (what `batch` lets a user set).
nlohmann::json RunOptionsJson(const RunOptions& o) {
  return {{"model", o.model_path},
          {"holdout", o.holdout},
          {"camera", o.camera_json},
          {"max_image_size", o.max_image_size},
          {"frames", o.video_frames},
          {"cameras_from", o.cameras_from},
          {"expression_change", o.expression_change},
          {"min_expression_gain", o.min_expression_gain},
          {"executable", o.executable}};
}

RunOptions RunOptionsFromJson(const nlohmann::json& j) {
  RunOptions o;
  o.model_path = j.value("model", o.model_path);
  o.holdout = j.value("holdout", o.holdout);
  o.camera_json = j.value("camera", o.camera_json);
  o.max_image_size = j.value("max_image_size", o.max_image_size);
  o.video_frames = j.value("frames", o.video_frames);
  o.cameras_from = j.value("cameras_from", o.cameras_from);
  o.expression_change = j.value("expression_change", o.expression_change);
  o.min_expression_gain = j.value("min_expression_gain", o.min_expression_gain);
  o.executable = j.value("executable", o.executable);
  return o;
}

// A small picture of the result: the first held-out view's render, else the textured mesh
// rendered from the middle camera. Empty when the run made no mesh.
std::string MakeThumbnail(const BatchPlan& plan, const std::string& name) {
  const std::string ws = JoinPath(plan.out_dir, name);
  cv::Mat picture;
  const std::string renders = JoinPath(ws, "eval/renders_embree");
  if (DirExists(renders)) {
    for (const std::string& f : ListDirectory(renders)) {
      if (FileExtensionLower(f) == ".png") {
        picture = ReadImage(JoinPath(renders, f));
        break;
      }
    }
  }
  const std::string mesh_path = JoinPath(ws, "texture/face.obj");
  if (picture.empty() && FileExists(mesh_path) && FileExists(JoinPath(ws, "sparse/images.txt"))) {
    const SparseModel model = ReadSparseModelText(JoinPath(ws, "sparse"));
    if (!model.images.empty()) {
      auto it = model.images.begin();
      std::advance(it, model.images.size() / 2);
      const Camera& full = model.CameraOf(it->second);
      const double s = std::min(1.0, 320.0 / std::max(full.width, full.height));
      const Camera small = ResizeCamera(full, std::max(1, static_cast<int>(full.width * s)),
                                        std::max(1, static_cast<int>(full.height * s)));
      const RenderResult r = CreateRenderer(RendererType::kEmbree, ReadObjFile(mesh_path))
                                 ->Render(small, it->second.cam_from_world);
      r.color.convertTo(picture, CV_8UC3, 255.0);
    }
  }
  if (picture.empty()) return "";
  const double s = 200.0 / std::max(picture.cols, picture.rows);
  cv::Mat thumb;
  cv::resize(picture, thumb, cv::Size(), s, s, cv::INTER_AREA);
  const std::string rel = "thumbnails/" + name + ".jpg";
  CreateDirs(JoinPath(plan.out_dir, "thumbnails"));
  WriteImage(JoinPath(plan.out_dir, rel), thumb);
  return rel;
}

// One row per capture, sortable by any column (a click on its header), thumbnails beside.
std::string SummaryHtml(const BatchPlan& plan, const std::vector<BatchEntry>& entries) {
  std::ostringstream h;
  int ok = 0;
  for (const auto& e : entries) ok += e.status == "ok";
  h << "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>facemvs batch</title>\n"
    << "<style>body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse}"
       "th,td{padding:4px 10px;border-bottom:1px solid #ddd;text-align:right}"
       "td.t,th.t{text-align:left}th{cursor:pointer;background:#f3f3f3;user-select:none}"
       "tr.failed,tr.cancelled{background:#fdecea}tr.running,tr.pending{background:#fff8e1}"
       "img{display:block;max-height:120px}</style></head><body>\n"
    << "<h1>facemvs batch</h1>\n<p>" << entries.size() << " captures from "
    << HtmlEscape(plan.captures_dir) << ", " << ok << " finished, scheduler "
    << HtmlEscape(plan.scheduler);
  if (!plan.run.cameras_from.empty() && plan.run.cameras_from != "colmap") {
    h << ", cameras from " << HtmlEscape(plan.run.cameras_from);
  }
  h << ". Held-out PSNR counts the mask pixels the mesh misses; click a heading to sort.</p>\n"
    << "<table id=\"s\"><thead><tr><th class=\"t\">render</th><th class=\"t\">capture</th>"
       "<th class=\"t\">state</th><th>PSNR dB</th><th>SSIM</th><th>covered %</th>"
       "<th>accuracy mm</th><th>views</th><th>held out</th><th>seconds</th>"
       "<th class=\"t\">job</th><th class=\"t\">reason</th></tr></thead><tbody>\n";
  const auto num = [](bool has, double v, int digits) {
    return has ? "<td data-v=\"" + FormatFixed(v, 6) + "\">" + FormatFixed(v, digits) + "</td>"
               : std::string("<td data-v=\"\">-</td>");
  };
  for (const BatchEntry& e : entries) {
    h << "<tr class=\"" << HtmlEscape(e.status) << "\"><td class=\"t\">";
    if (!e.thumbnail.empty()) {
      h << "<img src=\"" << HtmlEscape(e.thumbnail) << "\" alt=\"" << HtmlEscape(e.name) << "\">";
    }
    h << "</td><td class=\"t\"><a href=\"" << HtmlEscape(e.name) << "/eval/report.html\">"
      << HtmlEscape(e.name) << "</a></td><td class=\"t\">" << HtmlEscape(e.status)
      << (e.job_state.empty() ? "" : " (" + HtmlEscape(e.job_state) + ")") << "</td>"
      << num(e.has_images, e.psnr, 2) << num(e.has_images, e.ssim, 3)
      << num(e.has_images, 100 * e.coverage, 1) << num(e.has_geometry, e.accuracy_median_mm, 3)
      << num(e.status == "ok", e.views_registered, 0) << num(e.status == "ok", e.views_held_out, 0)
      << num(e.seconds > 0, e.seconds, 0) << "<td class=\"t\">" << HtmlEscape(e.job_id)
      << "</td><td class=\"t\">" << HtmlEscape(e.error) << "</td></tr>\n";
  }
  h << "</tbody></table>\n<script>\n"
       "document.querySelectorAll('#s th').forEach((th,i)=>th.addEventListener('click',()=>{\n"
       "const b=document.querySelector('#s tbody'),rows=[...b.rows],"
       "up=th.dataset.up!=='1';th.dataset.up=up?'1':'0';\n"
       "const key=r=>{const c=r.cells[i];return c.dataset.v!==undefined?"
       "(c.dataset.v===''?-Infinity:parseFloat(c.dataset.v)):c.textContent.toLowerCase();};\n"
       "rows.sort((a,b)=>{const x=key(a),y=key(b);return (x<y?-1:x>y?1:0)*(up?1:-1);});\n"
       "rows.forEach(r=>b.appendChild(r));}));\n</script>\n</body></html>\n";
  return h.str();
}

void WriteSummaries(const BatchPlan& plan, const std::vector<BatchEntry>& entries) {
  std::ostringstream csv;
  csv << "capture,status,seconds,psnr_db,ssim,coverage,psnr_covered_db,accuracy_median_mm,"
         "views_registered,views_held_out,scheduler,job_id,job_state,error\n";
  nlohmann::json json = nlohmann::json::array();
  for (const BatchEntry& e : entries) {
    const auto opt = [](bool has, double v) { return has ? std::to_string(v) : std::string(); };
    csv << CsvField(e.name) << "," << e.status << "," << e.seconds << ","
        << opt(e.has_images, e.psnr) << "," << opt(e.has_images, e.ssim) << ","
        << opt(e.has_images, e.coverage) << "," << opt(e.has_images, e.psnr_covered) << ","
        << opt(e.has_geometry, e.accuracy_median_mm) << ","
        << (e.status == "ok" ? std::to_string(e.views_registered) : "") << ","
        << (e.status == "ok" ? std::to_string(e.views_held_out) : "") << "," << plan.scheduler
        << "," << e.job_id << "," << e.job_state << "," << CsvField(e.error) << "\n";
    nlohmann::json j = e.ToJson();
    j["scheduler"] = plan.scheduler;
    json.push_back(j);
  }
  WriteFileAtomic(JoinPath(plan.out_dir, "summary.csv"), csv.str());
  WriteFileAtomic(JoinPath(plan.out_dir, "summary.json"), json.dump(2) + "\n");
  WriteFileAtomic(JoinPath(plan.out_dir, "summary.html"), SummaryHtml(plan, entries));
}

// Captures run on this machine's threads, in this process.
class LocalScheduler : public BatchScheduler {
 public:
  explicit LocalScheduler(int jobs) : jobs_(jobs) {}
  std::string Name() const override { return "local"; }
  std::string Submit(const BatchPlan& plan, const std::vector<int>& indices) override {
    std::atomic<size_t> next{0};
    const auto worker = [&]() {
      for (size_t k = next++; k < indices.size(); k = next++) {
        const std::string& name = plan.names[indices[k]];
        LogInfo("batch: capture ", k + 1, "/", indices.size(), ": ", name);
        const BatchEntry e = RunBatchCapture(plan, name);
        WriteFileAtomic(EntryPath(plan, name), e.ToJson().dump(2) + "\n");
      }
    };
    std::vector<std::thread> threads;
    for (int j = 0; j < std::min<int>(jobs_, static_cast<int>(indices.size())); ++j) {
      threads.emplace_back(worker);
    }
    for (auto& t : threads) t.join();
    return "";
  }
  std::map<int, TaskState> Query(const BatchPlan&, const BatchPlan::Job&) override { return {}; }

 private:
  int jobs_;
};

std::vector<std::string> CaptureFolders(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.is_directory()) names.push_back(entry.path().filename().string());
  }
  std::sort(names.begin(), names.end());
  return names;
}

std::string Absolute(const std::string& p) { return fs::absolute(p).lexically_normal().string(); }

}  // namespace

nlohmann::json BatchEntry::ToJson() const {
  nlohmann::json j = {{"capture", name},
                      {"status", status},
                      {"seconds", seconds},
                      {"error", error},
                      {"views_registered", views_registered},
                      {"views_held_out", views_held_out},
                      {"thumbnail", thumbnail},
                      {"job_id", job_id},
                      {"job_state", job_state}};
  if (has_images) {
    j["psnr_db"] = psnr;
    j["ssim"] = ssim;
    j["coverage"] = coverage;
    j["psnr_covered_db"] = psnr_covered;
  }
  if (has_geometry) j["accuracy_median_mm"] = accuracy_median_mm;
  return j;
}

BatchEntry BatchEntry::FromJson(const nlohmann::json& j) {
  BatchEntry e;
  e.name = j.value("capture", "");
  e.status = j.value("status", "");
  e.seconds = j.value("seconds", 0.0);
  e.error = j.value("error", "");
  e.views_registered = j.value("views_registered", 0);
  e.views_held_out = j.value("views_held_out", 0);
  e.thumbnail = j.value("thumbnail", "");
  e.job_id = j.value("job_id", "");
  e.job_state = j.value("job_state", "");
  e.has_images = j.contains("psnr_db");
  if (e.has_images) {
    e.psnr = j["psnr_db"].get<double>();
    e.ssim = j.value("ssim", 0.0);
    e.coverage = j.value("coverage", 0.0);
    e.psnr_covered = j.value("psnr_covered_db", e.psnr);
  }
  e.has_geometry = j.contains("accuracy_median_mm");
  if (e.has_geometry) e.accuracy_median_mm = j["accuracy_median_mm"].get<double>();
  return e;
}

nlohmann::json BatchPlan::ToJson() const {
  nlohmann::json jobs_json = nlohmann::json::array();
  for (const Job& job : jobs) jobs_json.push_back({{"id", job.id}, {"indices", job.indices}});
  return {{"captures_dir", captures_dir}, {"out_dir", out_dir},         {"captures", names},
          {"scheduler", scheduler},       {"run", RunOptionsJson(run)}, {"jobs", jobs_json}};
}

BatchPlan BatchPlan::FromJson(const nlohmann::json& j) {
  BatchPlan p;
  p.captures_dir = j.at("captures_dir").get<std::string>();
  p.out_dir = j.at("out_dir").get<std::string>();
  p.names = j.at("captures").get<std::vector<std::string>>();
  p.scheduler = j.value("scheduler", "local");
  p.run = RunOptionsFromJson(j.at("run"));
  for (const auto& job : j.value("jobs", nlohmann::json::array())) {
    p.jobs.push_back({job.at("id").get<std::string>(), job.at("indices").get<std::vector<int>>()});
  }
  return p;
}

BatchPlan BatchPlan::Read(const std::string& out_dir) {
  const std::string path = JoinPath(out_dir, kPlanFile);
  if (!FileExists(path)) {
    ThrowError("batch: '", out_dir, "' holds no batch (no ", kPlanFile,
               "); start one with 'facemvs batch CAPTURES --out ", out_dir, "'.");
  }
  try {
    return FromJson(nlohmann::json::parse(ReadFileToString(path)));
  } catch (const nlohmann::json::exception& e) {
    ThrowError("batch: '", path, "' is damaged (", e.what(), "); start the batch again.");
  }
}

void BatchPlan::Write() const {
  WriteFileAtomic(JoinPath(out_dir, kPlanFile), ToJson().dump(2) + "\n");
}

const BatchPlan::Job* BatchPlan::JobOf(int index) const {
  for (auto it = jobs.rbegin(); it != jobs.rend(); ++it) {
    if (std::find(it->indices.begin(), it->indices.end(), index) != it->indices.end()) {
      return &*it;
    }
  }
  return nullptr;
}

void BatchOptions::Check() const {
  if (captures_dir.empty() || !DirExists(captures_dir)) {
    ThrowError("batch: the captures folder '", captures_dir, "' does not exist.");
  }
  if (out_dir.empty()) ThrowError("batch needs --out.");
  if (jobs < 1) ThrowError("--jobs must be at least 1.");
  if (scheduler != "local" && scheduler != "slurm") {
    ThrowError("--scheduler must be local or slurm, not '", scheduler, "'.");
  }
  if (scheduler == "local" && !wait) {
    ThrowError(
        "batch: --no-wait needs a scheduler that runs captures elsewhere (--scheduler slurm).");
  }
  if (slurm.max_parallel < 0) ThrowError("--max-parallel must be 0 (no limit) or more.");
  if (slurm.cpus_per_task < 1) ThrowError("--cpus-per-task must be at least 1.");
  run.CheckExpression();
  if (run.IsRig() && !DirExists(run.cameras_from)) {
    ThrowError("batch: --cameras-from '", run.cameras_from,
               "' is neither colmap nor a workspace or COLMAP model folder of the rig.");
  }
}

std::unique_ptr<BatchScheduler> MakeBatchScheduler(const BatchOptions& o) {
  if (o.scheduler == "slurm") return batch_internal::MakeSlurmScheduler(o.slurm);
  return std::make_unique<LocalScheduler>(o.jobs);
}

BatchEntry RunBatchCapture(const BatchPlan& plan, const std::string& name) {
  BatchEntry e;
  e.name = name;
  const auto start = std::chrono::steady_clock::now();
  try {
    const std::string capture = JoinPath(plan.captures_dir, name);
    RunOptions run = plan.run;
    run.images_dir = DirExists(JoinPath(capture, "images")) ? JoinPath(capture, "images") : capture;
    // A capture that is a video: the one video file in a folder without photos.
    if (!DirExists(JoinPath(capture, "images"))) {
      std::vector<std::string> videos;
      for (const std::string& f : ListDirectory(capture)) {
        if (IsVideoPath(f)) videos.push_back(JoinPath(capture, f));
      }
      if (videos.size() == 1 && ListImages(capture).empty()) run.images_dir = videos[0];
    }
    run.workspace = JoinPath(plan.out_dir, name);
    const bool rig = run.IsRig();
    if (run.IsVideo() && DirExists(JoinPath(capture, "sparse")) &&
        FileExists(JoinPath(capture, "truth/mesh.obj"))) {
      // A synthetic video: its sparse/ holds every frame's true camera, to measure against.
      run.reference_cameras = JoinPath(capture, "sparse");
    } else if (rig && DirExists(JoinPath(capture, "sparse")) &&
               FileExists(JoinPath(capture, "truth/mesh.obj"))) {
      // A synthetic rig capture: the rig may be a reconstruction in its own frame; its true
      // cameras align it to the truth.
      run.reference_cameras = JoinPath(capture, "sparse");
    } else if (!rig && DirExists(JoinPath(capture, "sparse")) && run.import_path.empty()) {
      run.cameras_from = "import";
      run.import_path = JoinPath(capture, "sparse");
    }
    // Synthetic captures carry their truth: measure against it (in their cameras' frame).
    if (run.reference_mesh.empty() && FileExists(JoinPath(capture, "truth/mesh.obj")) &&
        (run.cameras_from != "colmap" || !run.reference_cameras.empty())) {
      run.reference_mesh = JoinPath(capture, "truth/mesh.obj");
    }
    // The true face masks where the capture has them (3DMM subjects); otherwise the run's own
    // held-out masks (the true head masks would count the hair and neck a face run leaves).
    if (run.eval_masks_dir.empty() && DirExists(JoinPath(capture, "truth/face_masks"))) {
      run.eval_masks_dir = JoinPath(capture, "truth/face_masks");
    }
    const RunSummary s = RunPipeline(run);
    e.status = "ok";
    if (s.report.contains("images")) {
      e.has_images = true;
      e.psnr = s.report["images"]["psnr_mean"].get<double>();
      e.ssim = s.report["images"]["ssim_mean"].get<double>();
      e.coverage = s.report["images"].value("coverage_mean", 1.0);
      e.psnr_covered = s.report["images"].value("psnr_covered_mean", e.psnr);
    }
    if (s.report.contains("geometry")) {
      e.has_geometry = true;
      e.accuracy_median_mm = s.report["geometry"]["accuracy_median_mm"].get<double>();
    }
    if (s.report.contains("capture")) {
      e.views_registered = s.report["capture"].value("views_registered", 0);
      e.views_held_out = s.report["capture"].value("views_held_out", 0);
    }
  } catch (const std::exception& ex) {
    e.status = "failed";
    e.error = ex.what();
    LogWarning("batch: ", name, " failed: ", ex.what());
  }
  try {
    e.thumbnail = MakeThumbnail(plan, name);
  } catch (const std::exception& ex) {
    LogWarning("batch: no thumbnail for ", name, ": ", ex.what());
  }
  e.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return e;
}

BatchEntry RunBatchTask(const std::string& out_dir, int index) {
  const BatchPlan plan = BatchPlan::Read(out_dir);
  if (index < 0 || index >= static_cast<int>(plan.names.size())) {
    ThrowError("batch: task ", index, " is not a capture of the batch in '", out_dir, "' (",
               plan.names.size(), " captures).");
  }
  const std::string& name = plan.names[index];
  LogInfo("batch: task ", index, ": capture ", name);
  // The scheduler's ids of this task, for reading its state back later.
  const char* job = std::getenv("SLURM_JOB_ID");
  const char* array_job = std::getenv("SLURM_ARRAY_JOB_ID");
  if (job && array_job) {
    CreateDirs(JoinPath(plan.out_dir, name));
    const nlohmann::json marker = {
        {"slurm_job_id", job}, {"array_job_id", array_job}, {"index", index}};
    WriteFileAtomic(JoinPath(JoinPath(plan.out_dir, name), batch_internal::kBatchTaskFile),
                    marker.dump() + "\n");
  }
  const BatchEntry e = RunBatchCapture(plan, name);
  WriteFileAtomic(EntryPath(plan, name), e.ToJson().dump(2) + "\n");
  return e;
}

std::vector<BatchEntry> RunBatch(const BatchOptions& o) {
  o.Check();
  EnsureWritableDir(o.out_dir);
  BatchPlan plan;
  const std::string out = Absolute(o.out_dir);
  if (o.resume && FileExists(JoinPath(out, kPlanFile))) plan = BatchPlan::Read(out);
  const std::string earlier_scheduler = plan.scheduler.empty() ? "local" : plan.scheduler;
  plan.captures_dir = Absolute(o.captures_dir);
  plan.out_dir = out;
  plan.scheduler = o.scheduler;
  plan.run = o.run;
  if (o.run.IsRig()) {
    plan.run.cameras_from = Absolute(o.run.cameras_from);
  }
  // A resumed batch keeps its captures' order (running tasks refer to them by index) and
  // appends new ones.
  for (const std::string& name : CaptureFolders(o.captures_dir)) {
    if (std::find(plan.names.begin(), plan.names.end(), name) == plan.names.end()) {
      plan.names.push_back(name);
    }
  }
  if (plan.names.empty()) ThrowError("batch: '", o.captures_dir, "' has no capture sub-folders.");
  std::vector<int> todo;
  for (int i = 0; i < static_cast<int>(plan.names.size()); ++i) {
    const std::string entry = EntryPath(plan, plan.names[i]);
    if (o.resume && FileExists(entry)) {
      try {
        if (BatchEntry::FromJson(nlohmann::json::parse(ReadFileToString(entry))).status == "ok") {
          continue;
        }
      } catch (const nlohmann::json::exception&) {
      }
    }
    todo.push_back(i);
  }
  if (todo.empty()) {
    LogInfo("batch: every capture has a finished result; nothing to resume");
    return CollectBatch(out, false);
  }
  if (o.resume) {
    // A capture still queued or running would run twice.
    BatchOptions earlier;
    earlier.scheduler = earlier_scheduler;
    const std::unique_ptr<BatchScheduler> previous = MakeBatchScheduler(earlier);
    for (const auto& job : plan.jobs) {
      if (job.id == "local") continue;
      for (const auto& [i, st] : previous->Query(plan, job)) {
        if (!st.Finished() && plan.JobOf(i) == &job) {
          ThrowError("batch: capture ", plan.names[i], " is still ",
                     st.state == "PENDING" ? "pending" : "running", " as Slurm task ", st.job_id,
                     "; wait for it or scancel ", job.id, " before --resume.");
        }
      }
    }
    std::string names;
    for (int i : todo) names += (names.empty() ? "" : ", ") + plan.names[i];
    LogInfo("batch: resuming ", todo.size(), " of ", plan.names.size(), " captures: ", names);
  }
  std::error_code ec;
  for (int i : todo) fs::remove(EntryPath(plan, plan.names[i]), ec);
  plan.Write();  // tasks read it
  const std::unique_ptr<BatchScheduler> scheduler = MakeBatchScheduler(o);
  std::string job_id;
  try {
    job_id = scheduler->Submit(plan, todo);
  } catch (const Error&) {
    // Nothing was submitted: a new batch leaves no plan behind.
    if (plan.jobs.empty()) fs::remove(JoinPath(out, kPlanFile), ec);
    throw;
  }
  plan.jobs.push_back({job_id.empty() ? "local" : job_id, todo});
  plan.Write();
  if (!job_id.empty()) {
    LogInfo("batch: submitted ", todo.size(), " captures as ", scheduler->Name(), " job ", job_id);
  }
  return CollectBatch(out, o.wait);
}

std::vector<BatchEntry> CollectBatch(const std::string& out_dir, bool wait) {
  const BatchPlan plan = BatchPlan::Read(out_dir);
  BatchOptions so;
  so.scheduler = plan.scheduler;
  const std::unique_ptr<BatchScheduler> scheduler = MakeBatchScheduler(so);
  std::map<std::string, std::map<int, TaskState>> states;  // by job id
  const auto query = [&]() {
    states.clear();
    for (const auto& job : plan.jobs) {
      if (job.id != "local") states[job.id] = scheduler->Query(plan, job);
    }
  };
  query();
  std::string last;
  while (wait) {
    int pending = 0, running = 0, finished = 0;
    for (int i = 0; i < static_cast<int>(plan.names.size()); ++i) {
      const BatchPlan::Job* job = plan.JobOf(i);
      if (!job || job->id == "local") continue;
      const auto it = states[job->id].find(i);
      if (it == states[job->id].end()) continue;
      pending += it->second.state == "PENDING";
      running += it->second.state == "RUNNING";
      finished += it->second.Finished();
    }
    const std::string line =
        StrCat(running, " running, ", pending, " pending, ", finished, " finished");
    if (line != last) LogInfo("batch: ", line);
    last = line;
    if (pending + running == 0) break;
    std::this_thread::sleep_for(std::chrono::seconds(2));
    query();
  }
  std::vector<BatchEntry> entries;
  std::vector<size_t> order(plan.names.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(),
            [&](size_t a, size_t b) { return plan.names[a] < plan.names[b]; });
  for (size_t i : order) {
    const std::string& name = plan.names[i];
    BatchEntry e;
    e.name = name;
    const std::string entry_path = EntryPath(plan, name);
    bool has_entry = false;
    if (FileExists(entry_path)) {
      try {
        e = BatchEntry::FromJson(nlohmann::json::parse(ReadFileToString(entry_path)));
        e.name = name;
        has_entry = true;
      } catch (const nlohmann::json::exception&) {
      }
    }
    const BatchPlan::Job* job = plan.JobOf(static_cast<int>(i));
    TaskState st;
    if (job && job->id != "local") {
      const auto it = states[job->id].find(static_cast<int>(i));
      if (it != states[job->id].end()) st = it->second;
      e.job_id = st.job_id.empty() ? StrCat(job->id, "_", i) : st.job_id;
      e.job_state = st.state;
    }
    batch_internal::Resolve(plan, job, st, has_entry, &e);
    entries.push_back(e);
  }
  WriteSummaries(plan, entries);
  return entries;
}

namespace batch_internal {

void Resolve(const BatchPlan& plan, const BatchPlan::Job* job, const TaskState& st, bool has_entry,
             BatchEntry* e) {
  const std::string& s = st.state;
  if (s == "PENDING" || s == "RUNNING") {
    e->status = s == "PENDING" ? "pending" : "running";
    e->error.clear();
    return;
  }
  if (s.rfind("CANCELLED", 0) == 0) {
    e->status = "cancelled";
    e->error =
        "The Slurm task was cancelled before it finished; rerun it with 'facemvs batch "
        "... --resume'.";
    return;
  }
  if (has_entry) return;
  e->status = "failed";
  const std::string log = StrCat(plan.out_dir, "/slurm/", e->job_id, ".log");
  if (s == "TIMEOUT") {
    e->error = "The Slurm task reached its time limit; give it more time or fewer views.";
  } else if (s == "OUT_OF_MEMORY") {
    e->error = "The Slurm task ran out of memory; ask for more or lower --max-image-size.";
  } else if (s == "NODE_FAIL" || s == "BOOT_FAIL") {
    e->error = StrCat("The Slurm node failed (", s, "); rerun with --resume.");
  } else if (!s.empty()) {
    e->error = StrCat("The task ended (", s, ", exit code ", st.exit_code,
                      ") without a result; see ", log, ".");
  } else if (job == nullptr) {
    e->error = "Not run yet; run the batch again with --resume.";
  } else {
    e->error =
        "No result: the batch was stopped before this capture finished; rerun with --resume.";
  }
}

}  // namespace batch_internal

}  // namespace facemvs
