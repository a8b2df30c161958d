#include "facemvs/pipeline/run.h"

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <opencv2/imgproc.hpp>
#include <set>

#include "facemvs/calib/calibration.h"
#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/landmarks_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/process.h"
#include "facemvs/core/run_record.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/core/subject.h"
#include "facemvs/face/masks.h"
#include "facemvs/eval/geometry_metrics.h"
#include "facemvs/eval/report.h"
#include "facemvs/render/renderer.h"
#include "facemvs/face/face_stage.h"
#include "facemvs/mesh/reconstruct.h"
#include "facemvs/texture/texture.h"
#include "facemvs/morph/fit_stage.h"
#include "facemvs/mvs/depth_stage.h"
#include "facemvs/mvs/fusion.h"
#include "facemvs/pipeline/commands.h"
#include "facemvs/pipeline/versions.h"
#include "facemvs/sfm/sfm.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

struct Stage {
  std::string name;
  nlohmann::json options;             // a change reruns the stage
  std::vector<std::string> inputs;    // files or folders whose change reruns it
  std::vector<std::string> outputs;   // all must exist for the stage to count as done
  std::function<std::string()> run;   // returns "" or "skipped: REASON"
};

fs::file_time_type NewestTime(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return fs::file_time_type::min();
  if (!fs::is_directory(path, ec)) return fs::last_write_time(path, ec);
  fs::file_time_type newest = fs::last_write_time(path, ec);
  for (const auto& e : fs::recursive_directory_iterator(path, ec)) {
    newest = std::max(newest, e.last_write_time(ec));
  }
  return newest;
}

fs::file_time_type OldestOutputTime(const std::vector<std::string>& outputs) {
  fs::file_time_type oldest = fs::file_time_type::max();
  std::error_code ec;
  for (const auto& o : outputs) oldest = std::min(oldest, fs::last_write_time(o, ec));
  return oldest;
}

bool UpToDate(const Stage& s, const nlohmann::json& state) {
  if (s.outputs.empty() || !state.contains(s.name)) return false;
  if (state[s.name].value("options", "") != s.options.dump()) return false;
  for (const auto& o : s.outputs) {
    if (!FileExists(o) && !DirExists(o)) return false;
  }
  const auto oldest = OldestOutputTime(s.outputs);
  for (const auto& i : s.inputs) {
    if (NewestTime(i) > oldest) return false;
  }
  return true;
}

std::vector<std::string> HoldoutNames(const SparseModel& model, int k) {
  std::vector<std::string> names;
  for (const auto& [id, image] : model.images) names.push_back(image.name);
  std::sort(names.begin(), names.end());
  std::vector<std::string> out;
  for (size_t i = 0; k > 0 && i < names.size(); ++i) {
    if (static_cast<int>(i % k) == k - 1) out.push_back(names[i]);
  }
  return out;
}

// A colour-mapped PNG of a float map over its valid (> 0) values.
void WriteColorMap(const cv::Mat& map, const std::string& path, int colormap) {
  cv::Mat valid = map > 0;
  double lo = 0, hi = 1;
  cv::minMaxLoc(map, &lo, &hi, nullptr, nullptr, valid);
  cv::Mat scaled;
  map.convertTo(scaled, CV_8U, hi > lo ? 255.0 / (hi - lo) : 1, hi > lo ? -lo * 255.0 / (hi - lo) : 0);
  cv::Mat color;
  cv::applyColorMap(scaled, color, colormap);
  color.setTo(cv::Scalar::all(0), valid == 0);
  WriteImage(path, color);
}

// GrabCut subject masks of the held-out photos (cameras in `holdout`, photos in `images`),
// seeded by the subject's sparse points of `sparse` (the subject as all cameras frame it);
// a view where none can be made gets no file.
void WriteSubjectMasks(const SparseModel& all_cameras, const SparseModel& holdout,
                      const SparseModel& sparse, const std::string& images,
                      const std::string& out_dir) {
  SparseModel scene = all_cameras;
  scene.points3D = sparse.points3D;
  const std::vector<int64_t> ids = SubjectPointIds(scene, SubjectOptions());
  LogInfo("holdout: ", ids.size(), " of ", scene.points3D.size(), " sparse points are the subject");
  if (ids.size() < 20) return;
  CreateDirs(out_dir);
  for (const auto& [id, image] : holdout.images) {
    const Camera& camera = holdout.CameraOf(image);
    std::vector<Eigen::Vector2d> pixels;
    for (int64_t pid : ids) {
      const Eigen::Vector3d p = image.cam_from_world * scene.points3D.at(pid).xyz;
      if (p.z() > 0) pixels.push_back(camera.Project(p));
    }
    const cv::Mat mask = SubjectMask(ReadImage(JoinPath(images, image.name)), pixels,
                                     SubjectMaskOptions());
    if (!mask.empty()) WriteImage(JoinPath(out_dir, FileStem(image.name) + ".png"), mask);
  }
}

}  // namespace

const std::vector<std::string>& PipelineStages() {
  static const std::vector<std::string> stages = {
      "calibrate", "cameras", "landmarks", "mask",   "holdout", "depth", "fuse",
      "fit",       "mesh",    "texture",   "render", "eval",    "report"};
  return stages;
}

void RunOptions::Check() const {
  if (workspace.empty()) ThrowError("run needs --workspace.");
  if (images_dir.empty()) ThrowError("run needs the folder of photos.");
  if (sfm_init != "auto" && sfm_init != "colmap" && sfm_init != "landmarks") {
    ThrowError("--sfm-init must be auto, colmap or landmarks, not '", sfm_init, "'.");
  }
  if (!DirExists(images_dir)) {
    ThrowError("run: the photo folder '", images_dir, "' does not exist.");
  }
  if (cameras_from != "colmap" && cameras_from != "import") {
    ThrowError("--cameras-from must be colmap or import, not '", cameras_from, "'.");
  }
  if (cameras_from == "import" && import_path.empty()) {
    ThrowError("--cameras-from import needs --import (a COLMAP model folder or transforms.json).");
  }
  if (holdout < 0 || holdout == 1) ThrowError("--holdout must be 0 (none) or at least 2.");
  const auto& stages = PipelineStages();
  for (const std::string* s : {&from_stage, &to_stage}) {
    if (!s->empty() && std::find(stages.begin(), stages.end(), *s) == stages.end()) {
      ThrowError("Unknown stage '", *s, "'; stages are calibrate, cameras, landmarks, mask, ",
                 "holdout, depth, fuse, fit, mesh, texture, render, eval, report.");
    }
  }
}

RunSummary RunPipeline(const RunOptions& o) {
  o.Check();
  EnsureWritableDir(o.workspace);
  // A run killed while writing leaves its temporary files (NAME.tmp.PID.N, never read): gone.
  {
    std::error_code ec;
    std::vector<fs::path> stale;
    for (const auto& e : fs::recursive_directory_iterator(o.workspace, ec)) {
      if (e.is_regular_file(ec) && e.path().filename().string().find(".tmp.") != std::string::npos) {
        stale.push_back(e.path());
      }
    }
    for (const auto& p : stale) fs::remove(p, ec);
  }
  const std::string ws = o.workspace;
  const auto at = [&](const std::string& p) { return JoinPath(ws, p); };
  std::string model_path = o.model_path;
  if (model_path.empty() && std::getenv("FACEMVS_MODEL")) model_path = std::getenv("FACEMVS_MODEL");
  if (model_path == "none") model_path.clear();
  const nlohmann::json versions = BuildVersions();
  const nlohmann::json run_options = {
      {"images", o.images_dir}, {"calibration", o.calibration_dir}, {"camera", o.camera_json},
      {"cameras_from", o.cameras_from}, {"import", o.import_path}, {"model", model_path},
      {"holdout", o.holdout}, {"reference", o.reference_mesh}, {"max_image_size", o.max_image_size}};
  std::string camera_json = o.camera_json;
  if (!o.calibration_dir.empty()) camera_json = at("calibration/camera.json");
  // The held-out views follow from all cameras (written by the cameras stage, which a
  // resumed run may skip).
  const auto held_out = [&]() {
    return HoldoutNames(ReadSparseModelText(at("eval/cameras_all")), o.holdout);
  };
  std::vector<std::string> holdout;
  RunSummary summary;

  std::vector<Stage> stages;
  stages.push_back({"calibrate", {{"dir", o.calibration_dir}}, {o.calibration_dir},
                    {at("calibration/camera.json")}, [&]() -> std::string {
                      if (o.calibration_dir.empty()) return "skipped: no chessboard photos given";
                      CalibrationOptions c;
                      c.images_dir = o.calibration_dir;
                      const CalibrationResult r = RunCalibration(c);
                      CreateDirs(at("calibration"));
                      WriteFileAtomic(at("calibration/camera.json"), r.ToJson(c).dump(2) + "\n");
                      return "";
                    }});
  stages.push_back(
      {"cameras",
       {{"from", o.cameras_from},
        {"import", o.import_path},
        {"camera", camera_json},
        {"holdout", o.holdout},
        {"model", model_path},
        {"init", o.sfm_init}},
       {o.images_dir},
       {at("sparse/cameras.txt"), at("eval/cameras_all/cameras.txt")},
       [&]() -> std::string {
         std::string note;
         std::error_code ec;
         fs::remove(at("pose_sources.json"), ec);
         if (o.cameras_from == "import") {
           ImportOptions im;
           im.workspace = ws;
           im.images_dir = o.images_dir;
           if (FileExtensionLower(o.import_path) == ".json") {
             im.transforms_path = o.import_path;
           } else {
             im.colmap_dir = o.import_path;
           }
           RunImport(im);
         } else {
           SfmOptions s;
           s.images_dir = o.images_dir;
           s.workspace = ws;
           s.camera_json = camera_json;
           s.max_image_size = o.max_image_size;
           s.face.model_path = model_path;
           s.init = o.sfm_init;
           const SfmSummary r = RunSfm(s);
           if (r.registered < 3) {
             ThrowError("run: structure from motion registered ", r.registered, " of ", r.images,
                        " photos; at least 3 are needed.");
           }
           // Where each pose came from, for the report.
           nlohmann::json sources = {{"method", r.method},
                                     {"colmap_registered", r.colmap_registered},
                                     {"colmap_failure", r.colmap_failure},
                                     {"views", r.source},
                                     {"unregistered", r.unregistered}};
           WriteFileAtomic(at("pose_sources.json"), sources.dump(2) + "\n");
           if (r.method != "colmap") {
             note = StrCat("ran: face-aware recovery, ", r.face.from_landmarks.size(),
                           " views from landmarks, ", r.face.from_features.size(), " from features",
                           o.sfm_init == "landmarks"
                               ? std::string(" (COLMAP not run)")
                               : StrCat("; COLMAP registered ", r.colmap_registered));
           }
         }
         // All cameras are kept for evaluation; the reconstruction sees the others only.
         SparseModel all = ReadSparseModel(at("sparse"));
         WriteSparseModelText(all, at("eval/cameras_all"));
         SparseModel kept = all;
         const std::vector<std::string> out = HoldoutNames(all, o.holdout);
         const std::set<std::string> out_set(out.begin(), out.end());
         SparseModel held = all;
         for (const auto& [id, image] : all.images) {
           if (out_set.count(image.name)) {
             kept.images.erase(id);
           } else {
             held.images.erase(id);
           }
         }
         for (auto& [id, image] : kept.images) {
           for (auto& p : image.points2D) p.point3D_id = -1;
         }
         // Points keep only the tracks of kept images; their 2D references are dropped.
         for (auto& [pid, p] : kept.points3D) {
           std::vector<TrackElement> track;
           for (const auto& t : p.track) {
             if (kept.images.count(t.image_id)) track.push_back(t);
           }
           p.track = track;
         }
         for (auto& [pid, p] : kept.points3D) {
           for (const auto& t : p.track) {
             auto& pts = kept.images.at(t.image_id).points2D;
             if (t.point2D_idx < static_cast<int>(pts.size())) pts[t.point2D_idx].point3D_id = pid;
           }
         }
         if (fs::exists(at("sparse/cameras.bin"))) {
           for (const char* f : {"cameras.bin", "images.bin", "points3D.bin"})
             fs::remove(at(std::string("sparse/") + f));
         }
         WriteSparseModelText(kept, at("sparse"));
         held.points3D.clear();
         for (auto& [id, image] : held.images) image.points2D.clear();
         WriteSparseModelText(held, at("eval/cameras_holdout"));
         return note;
       }});
  stages.push_back({"landmarks", {}, {at("sparse")}, {at("landmarks3d.txt")}, [&]() -> std::string {
                      LandmarksStageOptions l;
                      l.workspace = ws;
                      try {
                        RunLandmarksStage(l);
                      } catch (const Error& e) {
                        // No face, or a face in too few photos (a statue, a turned-away head):
                        // the capture is reconstructed as an object.
                        std::error_code ec;
                        fs::remove(at("landmarks3d.txt"), ec);
                        LogWarning("run: ", e.what(), " Reconstructing it as an object.");
                        return "skipped: no face capture (an object is reconstructed)";
                      }
                      return "";
                    }});
  stages.push_back({"mask",
                    {{"model", model_path}},
                    {at("landmarks3d.txt")},
                    {at("masks")},
                    [&]() -> std::string {
                      if (!FileExists(at("landmarks3d.txt"))) return "skipped: no landmarks";
                      MaskStageOptions m;
                      m.workspace = ws;
                      m.model_path = model_path;
                      const MaskSummary s = RunMaskStage(m);
                      return s.from_model || model_path.empty()
                                 ? ""
                                 : "ran: landmark hull (the model could not be fitted)";
                    }});
  // Evaluation masks of the held-out photos, from their cameras and what the other views
  // give (3D landmarks, or sparse points), never from the reconstruction being measured.
  stages.push_back({"holdout",
                    {{"model", model_path}, {"masks", o.eval_masks_dir}},
                    {at("eval/cameras_holdout"), at("landmarks3d.txt"), at("sparse")},
                    {at("eval/masks")},
                    [&]() -> std::string {
                      std::error_code ec;
                      fs::remove_all(at("eval/masks"), ec);
                      if (!o.eval_masks_dir.empty()) return "skipped: --eval-masks given";
                      holdout = held_out();
                      if (holdout.empty()) return "skipped: no held-out views (--holdout)";
                      // Face masks where the held-out view sees the face; the subject's
                      // GrabCut mask where it does not (or without landmarks); the whole
                      // photo where neither can be made.
                      SparseModel rest = ReadSparseModelText(at("eval/cameras_holdout"));
                      const auto has_mask = [&](const Image& image) {
                        const std::string path = at("eval/masks/" + FileStem(image.name) + ".png");
                        return FileExists(path) && cv::countNonZero(ReadGrayImage(path)) > 0;
                      };
                      const auto drop_masked = [&]() {
                        for (auto it = rest.images.begin(); it != rest.images.end();) {
                          it = has_mask(it->second) ? rest.images.erase(it) : std::next(it);
                        }
                      };
                      const size_t total = rest.images.size();
                      if (FileExists(at("landmarks3d.txt"))) {
                        MaskStageOptions m;
                        m.workspace = ws;
                        m.model_path = model_path;
                        m.sparse_dir = at("eval/cameras_holdout");
                        m.out_dir = at("eval/masks");
                        m.require_any = false;
                        RunMaskStage(m);
                        drop_masked();
                      }
                      const size_t faces = total - rest.images.size();
                      if (!rest.images.empty()) {
                        WriteSubjectMasks(ReadSparseModelText(at("eval/cameras_all")), rest,
                                          ReadSparseModel(at("sparse")), at("images"),
                                          at("eval/masks"));
                        drop_masked();
                      }
                      const size_t whole = rest.images.size();
                      for (const auto& [id, image] : rest.images) {
                        const Camera& camera = rest.CameraOf(image);
                        CreateDirs(at("eval/masks"));
                        WriteImage(at("eval/masks/" + FileStem(image.name) + ".png"),
                                   cv::Mat(camera.height, camera.width, CV_8U, cv::Scalar(255)));
                      }
                      return StrCat("ran: ", faces, " face masks, ", total - faces - whole,
                                    " subject masks (GrabCut from sparse points), ", whole,
                                    " whole photos");
                    }});
  stages.push_back({"depth", {{"max_image_size", o.max_image_size}},
                    {at("sparse"), at("masks")},
                    {at("dense/stereo/fusion.cfg")}, [&]() -> std::string {
                      DepthStageOptions d;
                      d.workspace = ws;
                      d.max_image_size = o.max_image_size;
                      RunDepthStage(d);
                      return "";
                    }});
  stages.push_back({"fuse", {}, {at("dense/stereo/fusion.cfg")}, {at("fused.ply")},
                    [&]() -> std::string {
                      FusionOptions f;
                      f.workspace = ws;
                      RunFusion(f);
                      return "";
                    }});
  stages.push_back({"fit", {{"model", model_path}}, {at("fused.ply"), at("landmarks3d.txt")},
                    {at("fit/fit.json")}, [&]() -> std::string {
                      if (model_path.empty()) {
                        LogInfo("run: no face model (--model or FACEMVS_MODEL); fit skipped");
                        fs::remove(at("fused_regularized.ply"));  // from an earlier run with one
                        return "skipped: no face model given";
                      }
                      if (!FileExists(at("landmarks3d.txt"))) return "skipped: no landmarks";
                      FitStageOptions f;
                      f.workspace = ws;
                      f.model_path = model_path;
                      RunFitStage(f);
                      return "";
                    }});
  stages.push_back({"mesh", {}, {at("fused.ply"), at("fused_regularized.ply")},
                    {at("mesh/mesh.ply")}, [&]() -> std::string {
                      if (!o.executable.empty()) {
                        // CGAL's reconstructions break ties by heap address, so the mesh
                        // depends on the allocations made before it. A fresh process that
                        // sees the same arguments whatever the workspace's path (it runs
                        // inside it) makes that history, and so the mesh, reproducible.
                        CreateDirs(at("logs"));
                        ProcessOptions p;
                        p.log_path = at("logs/mesh.log");
                        p.working_directory = ws;
                        const int status = RunProcess({o.executable, "mesh", "--workspace", "."}, p);
                        if (status != 0) {
                          ThrowError("run: the mesh stage failed (exit status ", status, "); see '",
                                     p.log_path, "'.");
                        }
                        return "";
                      }
                      MeshStageOptions m;
                      m.workspace = ws;
                      RunMeshStage(m);
                      return "";
                    }});
  stages.push_back({"texture", {}, {at("mesh/mesh.ply"), at("fit/face_3dmm.obj")},
                    {at("texture/face.obj"), at("texture/face.glb")}, [&]() -> std::string {
                      TextureStageOptions t;
                      t.workspace = ws;
                      RunTextureStage(t);
                      return "";
                    }});
  stages.push_back({"render", {}, {at("texture/face.obj"), at("eval/cameras_holdout")},
                    {at("eval/renders_embree"), at("eval/renders_osmesa")}, [&]() -> std::string {
                      holdout = held_out();
                      if (holdout.empty()) return "skipped: no held-out views (--holdout)";
                      for (RendererType type : {RendererType::kEmbree, RendererType::kOSMesa}) {
                        RenderCommandOptions r;
                        r.mesh_path = at("texture/face.obj");
                        r.sparse_dir = at("eval/cameras_holdout");
                        r.out_dir = at(std::string("eval/renders_") + RendererTypeName(type));
                        r.renderer = type;
                        r.render.unlit = true;  // the texture holds the photos' shading
                        RunRender(r);
                      }
                      return "";
                    }});
  nlohmann::json report = nlohmann::json::object();
  stages.push_back({"eval", {}, {}, {}, [&]() -> std::string {
                      holdout = held_out();
                      if (!holdout.empty()) {
                        for (const char* name : {"embree", "osmesa"}) {
                          EvalCommandOptions e;
                          e.photos_dir = at("images");
                          e.renders_dir = at(std::string("eval/renders_") + name);
                          e.masks_dir = o.eval_masks_dir;
                          if (e.masks_dir.empty() && DirExists(at("eval/masks"))) {
                            e.masks_dir = at("eval/masks");
                          }
                          e.holdout = holdout;
                          e.out_json = at(std::string("eval/images_") + name + ".json");
                          report[std::string("images_") + name] = RunEval(e)["images"];
                        }
                        report["images"] = report["images_embree"];
                      }
                      if (!o.reference_mesh.empty()) {
                        EvalCommandOptions e;
                        e.reference_mesh = o.reference_mesh;
                        e.target = at("mesh/mesh.ply");
                        e.cameras_dir = at("eval/cameras_all");
                        if (!o.reference_cameras.empty()) {
                          e.cameras_dir = o.reference_cameras;
                          e.align = "cameras";
                          e.estimated_cameras_dir = at("eval/cameras_all");
                        }
                        e.out_json = at("eval/geometry.json");
                        report["geometry"] = RunEval(e)["geometry"];
                      }
                      return "";
                    }});
  stages.push_back({"report", {}, {}, {}, [&]() -> std::string { return ""; }});

  // Which stages this call may run.
  const auto& names = PipelineStages();
  const auto index_of = [&](const std::string& n, size_t fallback) {
    const auto it = std::find(names.begin(), names.end(), n);
    return it == names.end() ? fallback : static_cast<size_t>(it - names.begin());
  };
  const size_t first = index_of(o.from_stage, 0), last = index_of(o.to_stage, names.size() - 1);
  const std::string state_path = at("run_state.json");
  nlohmann::json state = FileExists(state_path)
                             ? nlohmann::json::parse(ReadFileToString(state_path), nullptr, false)
                             : nlohmann::json::object();
  if (state.is_discarded()) state = nlohmann::json::object();
  for (size_t i = 0; i < stages.size(); ++i) {
    Stage& s = stages[i];
    StageStatus st{s.name, "", 0};
    if (i < first || i > last) {
      st.status = "skipped: outside --from/--to";
      summary.stages.push_back(st);
      continue;
    }
    if (!o.force && UpToDate(s, state)) {
      st.status = "up to date";
      LogInfo("run: ", s.name, " is up to date");
      summary.stages.push_back(st);
      continue;
    }
    LogInfo("run: ", s.name);
    StageTimer timer(s.name);
    const std::string result = s.run();
    const nlohmann::json record = timer.Stop();
    st.seconds = record.value("wall_s", 0.0);
    st.status = result.empty() ? "ran" : result;
    AppendRunRecord(ws, versions, run_options, record);
    if (result.empty()) {
      state[s.name] = {{"options", s.options.dump()}};
      WriteFileAtomic(state_path, state.dump(2) + "\n");
    }
    summary.stages.push_back(st);
  }

  // The report: figures of held-out views, depth and confidence, landmarks; numbers; stages.
  if (last >= index_of("report", 0)) {
    CreateDirs(at("eval/figures"));
    nlohmann::json figures = nlohmann::json::array();
    holdout = held_out();
    for (size_t i = 0; i < holdout.size(); ++i) {
      const std::string& name = holdout[i];
      const std::string render = at("eval/renders_embree/" + name);
      if (!FileExists(render) || !FileExists(at("images/" + name))) continue;
      const cv::Mat photo = ReadImage(at("images/" + name)), image = ReadImage(render);
      if (photo.size() != image.size()) continue;
      cv::Mat diff, grey, heat;
      cv::absdiff(photo, image, diff);
      cv::cvtColor(diff, grey, cv::COLOR_BGR2GRAY);
      grey.convertTo(grey, CV_8U, 4.0);
      cv::applyColorMap(grey, heat, cv::COLORMAP_INFERNO);
      const std::string stem = FileStem(name);
      WriteImage(at("eval/figures/" + stem + "_error.png"), heat);
      figures.push_back({{"title", "held-out photo " + name}, {"path", "../images/" + name}});
      figures.push_back({{"title", "render (Embree) " + name}, {"path", "renders_embree/" + name}});
      figures.push_back({{"title", "|photo - render| x4 " + name},
                         {"path", "figures/" + stem + "_error.png"}});
    }
    const std::string fusion_cfg = at("dense/stereo/fusion.cfg");
    if (FileExists(fusion_cfg)) {
      std::istringstream lines(ReadFileToString(fusion_cfg));
      std::vector<std::string> views;
      for (std::string line; std::getline(lines, line);) {
        if (!line.empty()) views.push_back(line);
      }
      for (size_t k = 0; k < views.size() && k < 2; ++k) {
        const std::string& name = views[k * (views.size() - 1)];
        const std::string stem = FileStem(name);
        const std::string depth = at("dense/stereo/depth_maps/" + name + ".geometric.bin");
        const std::string conf = at("dense/stereo/confidence_maps/" + name + ".bin");
        if (FileExists(depth)) {
          WriteColorMap(ReadDenseMapFile(depth), at("eval/figures/" + stem + "_depth.png"),
                        cv::COLORMAP_TURBO);
          figures.push_back({{"title", "depth " + name}, {"path", "figures/" + stem + "_depth.png"}});
        }
        if (FileExists(conf)) {
          WriteColorMap(ReadDenseMapFile(conf), at("eval/figures/" + stem + "_confidence.png"),
                        cv::COLORMAP_VIRIDIS);
          figures.push_back(
              {{"title", "confidence " + name}, {"path", "figures/" + stem + "_confidence.png"}});
        }
        const std::string lm = at("landmarks/" + stem + ".txt");
        if (FileExists(lm) && FileExists(at("images/" + name))) {
          cv::Mat photo = ReadImage(at("images/" + name));
          for (const auto& p : ReadLandmarks(lm)) {
            cv::circle(photo, cv::Point2d(p.x(), p.y()), 2, cv::Scalar(0, 255, 0), -1);
          }
          WriteImage(at("eval/figures/" + stem + "_landmarks.png"), photo);
          figures.push_back(
              {{"title", "landmarks " + name}, {"path", "figures/" + stem + "_landmarks.png"}});
        }
      }
    }
    // Geometry error painted on the mesh (0 to 1 mm, turbo), seen from a held-out camera.
    // Counts come from the files, so that a resumed run (stages skipped) reports them too.
    nlohmann::json points = nlohmann::json::object();
    TriangleMesh mesh;
    if (FileExists(at("mesh/mesh.ply"))) {
      mesh = ReadPlyFile(at("mesh/mesh.ply"));
      points["mesh_faces"] = mesh.faces.size();
    }
    if (!o.reference_mesh.empty() && !mesh.vertices.empty() && !holdout.empty()) {
      const SparseModel cameras = ReadSparseModelText(at("eval/cameras_all"));
      Sim3d to_reference;
      if (!o.reference_cameras.empty()) {
        to_reference = AlignCameraCenters(cameras, ReadSparseModelText(o.reference_cameras));
      }
      const TriangleMesh reference = ReadMeshFile(o.reference_mesh);
      const std::vector<double> distance = DistancesToMesh(reference, mesh, to_reference);
      cv::Mat level(1, static_cast<int>(distance.size()), CV_8U);
      for (size_t i = 0; i < distance.size(); ++i) {
        level.at<uchar>(0, static_cast<int>(i)) =
            static_cast<uchar>(std::min(255.0, 255.0 * distance[i] / 0.001));
      }
      cv::Mat rgb;
      cv::applyColorMap(level, rgb, cv::COLORMAP_TURBO);
      mesh.colors.resize(mesh.vertices.size());
      for (size_t i = 0; i < mesh.vertices.size(); ++i) {
        const cv::Vec3b c = rgb.at<cv::Vec3b>(0, static_cast<int>(i));
        mesh.colors[i] = Eigen::Vector3f(c[2], c[1], c[0]) / 255.0f;
      }
      RenderOptions unlit;
      unlit.unlit = true;
      auto renderer = CreateRenderer(RendererType::kEmbree, mesh, unlit);
      for (const auto& [id, image] : cameras.images) {
        if (image.name != holdout[holdout.size() / 2]) continue;
        const RenderResult r = renderer->Render(cameras.CameraOf(image), image.cam_from_world);
        cv::Mat out;
        r.color.convertTo(out, CV_8UC3, 255.0);
        out.setTo(cv::Scalar::all(255), r.mask == 0);
        WriteImage(at("eval/figures/geometry_error.png"), out);
        figures.push_back({{"title", "distance to the reference, 0 (blue) to 1 mm (red), " + image.name},
                           {"path", "figures/geometry_error.png"}});
      }
    }
    nlohmann::json stage_rows = nlohmann::json::array();
    for (const auto& st : summary.stages) {
      stage_rows.push_back({{"name", st.name}, {"status", st.status}, {"seconds", st.seconds}});
    }
    report["stages"] = stage_rows;
    if (FileExists(at("fused.ply"))) points["fused"] = ReadPlyFile(at("fused.ply")).vertices.size();
    if (FileExists(at("fused_regularized.ply")) && FileExists(at("fit/fit.json"))) {
      const auto fit = nlohmann::json::parse(ReadFileToString(at("fit/fit.json")));
      points["regularize_dropped"] = fit["regularize"]["dropped"];
      points["regularize_added"] = fit["regularize"]["added"];
      points["regularized"] = fit["regularize"]["output"];
    }
    if (FileExists(at("texture/texture.json")) && FileExists(at("texture/face.png"))) {
      report["texture"] = nlohmann::json::parse(ReadFileToString(at("texture/texture.json")));
      cv::Mat atlas = ReadImage(at("texture/face.png"));
      const double shrink = std::min(1.0, 1024.0 / atlas.cols);
      cv::resize(atlas, atlas, cv::Size(), shrink, shrink, cv::INTER_AREA);
      WriteImage(at("eval/figures/texture_atlas.png"), atlas);
      figures.push_back({{"title", "texture atlas (" + std::to_string(report["texture"]["face"]["charts"].get<int>()) +
                                       " charts)"},
                         {"path", "figures/texture_atlas.png"}});
    }
    report["points"] = points;
    report["figures"] = figures;
    if (FileExists(at("pose_sources.json"))) {
      report["pose_sources"] = nlohmann::json::parse(ReadFileToString(at("pose_sources.json")));
    }
    report["note"] =
        "Held-out views are kept out of every reconstruction stage. Renders show the textured "
        "mesh, unlit.";
    summary.report_path = at("eval/report.json");
    WriteReport(report, summary.report_path, at("eval/report.html"));
  }
  summary.report = report;
  return summary;
}

}  // namespace facemvs
