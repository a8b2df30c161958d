#include "facemvs/pipeline/batch.h"

#include <atomic>
#include <chrono>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/logging.h"
#include "facemvs/sfm/sfm.h"
#include "facemvs/video/video_io.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

std::string CsvField(const std::string& s) {
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

BatchEntry RunOne(const BatchOptions& o, const std::string& name) {
  BatchEntry e;
  e.name = name;
  const auto start = std::chrono::steady_clock::now();
  try {
    const std::string capture = JoinPath(o.captures_dir, name);
    RunOptions run = o.run;
    run.images_dir = DirExists(JoinPath(capture, "images")) ? JoinPath(capture, "images") : capture;
    // A capture that is a video: the one video file in a folder without photos.
    if (!DirExists(JoinPath(capture, "images"))) {
      std::vector<std::string> videos;
      for (const std::string& f : ListDirectory(capture)) {
        if (IsVideoPath(f)) videos.push_back(JoinPath(capture, f));
      }
      if (videos.size() == 1 && ListImages(capture).empty()) run.images_dir = videos[0];
    }
    run.workspace = JoinPath(o.out_dir, name);
    if (run.IsVideo() && DirExists(JoinPath(capture, "sparse")) &&
        FileExists(JoinPath(capture, "truth/mesh.obj"))) {
      // A synthetic video: its sparse/ holds every frame's true camera, to measure against.
      run.reference_cameras = JoinPath(capture, "sparse");
    } else if (DirExists(JoinPath(capture, "sparse")) && run.import_path.empty()) {
      run.cameras_from = "import";
      run.import_path = JoinPath(capture, "sparse");
    }
    // Synthetic captures carry their truth: measure against it.
    if (run.reference_mesh.empty() && FileExists(JoinPath(capture, "truth/mesh.obj"))) {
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
  } catch (const std::exception& ex) {
    e.status = "failed";
    e.error = ex.what();
    LogWarning("batch: ", name, " failed: ", ex.what());
  }
  e.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return e;
}

}  // namespace

void BatchOptions::Check() const {
  if (captures_dir.empty() || !DirExists(captures_dir)) {
    ThrowError("batch: the captures folder '", captures_dir, "' does not exist.");
  }
  if (out_dir.empty()) ThrowError("batch needs --out.");
  if (jobs < 1) ThrowError("--jobs must be at least 1.");
}

std::vector<BatchEntry> RunBatch(const BatchOptions& o) {
  o.Check();
  EnsureWritableDir(o.out_dir);
  std::vector<std::string> names;
  for (const auto& entry : fs::directory_iterator(o.captures_dir)) {
    if (entry.is_directory()) names.push_back(entry.path().filename().string());
  }
  std::sort(names.begin(), names.end());
  if (names.empty()) {
    ThrowError("batch: '", o.captures_dir, "' has no capture sub-folders.");
  }
  std::vector<BatchEntry> entries(names.size());
  std::atomic<size_t> next{0};
  const auto worker = [&]() {
    for (size_t i = next++; i < names.size(); i = next++) {
      LogInfo("batch: capture ", i + 1, "/", names.size(), ": ", names[i]);
      entries[i] = RunOne(o, names[i]);
    }
  };
  std::vector<std::thread> threads;
  for (int j = 0; j < std::min<int>(o.jobs, static_cast<int>(names.size())); ++j) {
    threads.emplace_back(worker);
  }
  for (auto& t : threads) t.join();

  std::ostringstream csv;
  csv << "capture,status,seconds,psnr_db,ssim,coverage,psnr_covered_db,accuracy_median_mm,error\n";
  nlohmann::json json = nlohmann::json::array();
  for (const BatchEntry& e : entries) {
    csv << CsvField(e.name) << "," << e.status << "," << e.seconds << ","
        << (e.has_images ? std::to_string(e.psnr) : "") << ","
        << (e.has_images ? std::to_string(e.ssim) : "") << ","
        << (e.has_images ? std::to_string(e.coverage) : "") << ","
        << (e.has_images ? std::to_string(e.psnr_covered) : "") << ","
        << (e.has_geometry ? std::to_string(e.accuracy_median_mm) : "") << ","
        << CsvField(e.error) << "\n";
    nlohmann::json j = {{"capture", e.name}, {"status", e.status}, {"seconds", e.seconds},
                        {"error", e.error}};
    if (e.has_images) {
      j["psnr_db"] = e.psnr;
      j["ssim"] = e.ssim;
      j["coverage"] = e.coverage;
      j["psnr_covered_db"] = e.psnr_covered;
    }
    if (e.has_geometry) j["accuracy_median_mm"] = e.accuracy_median_mm;
    json.push_back(j);
  }
  WriteFileAtomic(JoinPath(o.out_dir, "summary.csv"), csv.str());
  WriteFileAtomic(JoinPath(o.out_dir, "summary.json"), json.dump(2) + "\n");
  return entries;
}

}  // namespace facemvs
