#include "facemvs/pipeline/run.h"

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <opencv2/core.hpp>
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
#include "facemvs/core/undistort.h"
#include "facemvs/core/subject.h"
#include "facemvs/eval/geometry_metrics.h"
#include "facemvs/eval/report.h"
#include "facemvs/face/face_stage.h"
#include "facemvs/face/masks.h"
#include "facemvs/face/visual_hull.h"
#include "facemvs/mesh/reconstruct.h"
#include "facemvs/morph/fit_stage.h"
#include "facemvs/morph/morphable_model.h"
#include "facemvs/mvs/depth_stage.h"
#include "facemvs/mvs/fusion.h"
#include "facemvs/pipeline/commands.h"
#include "facemvs/pipeline/versions.h"
#include "facemvs/render/renderer.h"
#include "facemvs/sfm/sfm.h"
#include "facemvs/texture/texture.h"
#include "facemvs/video/keyframes.h"
#include "facemvs/video/video_io.h"
#include "run_report.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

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

// The visual hull cuts at most this share of a held-out view's mask (the Buddha: 0-7 %).
constexpr double kMaxHullCut = 0.3;

// GrabCut subject masks of the held-out photos (cameras in `holdout`, photos in `images`),
// seeded by the subject's sparse points of `sparse` (the subject as all cameras frame it, off
// the board it stands on), then cut to the visual hull of the other photos' masks, made the
// same way; a view where none can be made gets no file.
void WriteSubjectMasks(const SparseModel& all_cameras, const SparseModel& holdout,
                       const SparseModel& sparse, const std::string& images,
                       const std::string& out_dir) {
  SparseModel scene = all_cameras;
  scene.points3D = sparse.points3D;
  // The subject's own outline: a board it stands on is not part of it.
  SubjectOptions subject;
  subject.keep_narrow_support = false;
  subject.cut_tolerances = 1.5;
  const std::vector<int64_t> ids = SubjectPointIds(scene, subject);
  LogInfo("holdout: ", ids.size(), " of ", scene.points3D.size(), " sparse points are the subject");
  if (ids.size() < 20) return;
  Eigen::AlignedBox3d box;
  for (int64_t pid : ids) box.extend(scene.points3D.at(pid).xyz);
  // The subject reaches past its features (a smooth crown holds none): a generous box.
  const Eigen::Vector3d pad = 0.15 * box.sizes();
  box = Eigen::AlignedBox3d(box.min() - pad, box.max() + pad);
  const auto mask_of = [&](const SparseModel& model, const Image& image,
                           const SubjectMaskOptions& options) {
    const Camera& camera = model.CameraOf(image);
    std::vector<Eigen::Vector2d> pixels;
    for (int64_t pid : ids) {
      const Eigen::Vector3d p = image.cam_from_world * scene.points3D.at(pid).xyz;
      if (p.z() > 0) pixels.push_back(camera.Project(p));
    }
    cv::Mat mask = SubjectMask(ReadImage(JoinPath(images, image.name)), pixels, options);
    return MaskedView{camera, image.cam_from_world, mask};
  };
  std::vector<const Image*> used;
  std::set<std::string> held;
  for (const auto& [id, image] : holdout.images) held.insert(image.name);
  for (const auto& [id, image] : scene.images) {
    if (!held.count(image.name) && FileExists(JoinPath(images, image.name))) used.push_back(&image);
  }
  std::vector<MaskedView> others(used.size());
  // The other views' masks bound the hull to within a pixel or two: at 512 px instead of the
  // Buddha photos' 800 the held-out masks differed by at most 0.3 %, in 32 s instead of 81.
  SubjectMaskOptions coarse;
  coarse.max_size = 512;
  const auto t0 = std::chrono::steady_clock::now();
  cv::parallel_for_(cv::Range(0, static_cast<int>(used.size())), [&](const cv::Range& range) {
    for (int i = range.start; i < range.end; ++i) others[i] = mask_of(scene, *used[i], coarse);
  });
  LogInfo("holdout: masks of the ", others.size(), " other views for their visual hull in ",
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), " s");
  CreateDirs(out_dir);
  for (const auto& [id, image] : holdout.images) {
    MaskedView view = mask_of(holdout, image, SubjectMaskOptions());
    if (view.mask.empty()) continue;
    VisualHullSummary s;
    const cv::Mat cut = CutToVisualHull(view, others, box, VisualHullOptions(), &s);
    // A hull that takes most of the mask means the sparse points are not the whole subject
    // (the box or the other masks hold a part of it): the photo's own mask is kept.
    const bool trusted = s.pixels_cut <= kMaxHullCut * s.pixels_in;
    LogInfo("holdout: ", image.name, ": the visual hull of ", s.views, " views cuts ", s.pixels_cut,
            " of the mask's ", s.pixels_in, " pixels (", s.seconds, " s)",
            trusted ? "" : "; too many: the photo's own mask is kept");
    WriteImage(JoinPath(out_dir, FileStem(image.name) + ".png"), trusted ? cut : view.mask);
  }
}

// What the stages of one run share.
struct RunContext {
  const RunOptions& o;
  std::string model_path;   // resolved: "" is no model
  std::string camera_json;  // given, or written by the calibrate stage
  nlohmann::json report = nlohmann::json::object();

  std::string at(const std::string& path) const { return JoinPath(o.workspace, path); }
  // The held-out views follow from all cameras (written by the cameras stage, which a
  // resumed run may skip).
  std::vector<std::string> HeldOut() const {
    return HoldoutNames(ReadSparseModelText(at("eval/cameras_all")), o.holdout);
  }
};

using Paths = std::vector<std::string>;

// One stage of `run`. A stage is up to date (and not run again) when its options are those
// it last ran with, all its outputs exist and none of its inputs is newer than them.
struct StageSpec {
  const char* name;
  const char* summary;                           // for `run --help`
  nlohmann::json (*options)(const RunContext&);  // a change reruns the stage
  Paths (*inputs)(const RunContext&);
  Paths (*outputs)(const RunContext&);
  // "" or why the stage does not apply to this run (checked before it runs).
  std::string (*skip)(const RunContext&);
  // "" or "ran: NOTE"; "skipped: REASON" when the work shows it does not apply.
  std::string (*run)(RunContext&);
};

nlohmann::json NoOptions(const RunContext&) { return nlohmann::json::object(); }
Paths NoPaths(const RunContext&) { return {}; }
std::string Applies(const RunContext&) { return ""; }

// PatchMatch sources per reference view for a video's closely spaced keyframes (see RunDepth).
constexpr int kVideoDepthSources = 6;
constexpr int kVideoBestK = 3;  // and the best 3 of their costs averaged

// The PatchMatch window of an object capture (no face found): 5 x 5 pixels, every pixel,
// instead of the 9 x 9 (11 x 11 until 2026-12-25), every second pixel, of smooth skin. On the
// real Buddha photos (reference cameras, 800 px, every 8th held out) the wide window rounds
// off the curls of the hair, and the mesh's outline then falls a pixel short of the photos'
// along them: held-out PSNR 23.31 -> 24.71 dB, SSIM 0.840 -> 0.879, 26.44 -> 27.27 dB on the
// covered pixels, depth 233 -> 169 s (7 x 7: 24.42 dB, 252 s; with the cost limit below:
// 24.69 dB).
// On 24 realistic renders of the scan's skin the small window loses what the wide one finds:
// recall at 1 mm 0.979 -> 0.862.
// Fewer samples match noise by chance more often, so the window asks a closer match: on four
// photos of random noise 120 points then fused where the wide window fused 46 (0.65: 22;
// 0.6: 8).
constexpr int kObjectWindowRadius = 2;
constexpr int kObjectWindowStep = 1;
constexpr double kObjectMaxCost = 0.6;
// Objects keep the geometric pass's far candidates (faces dropped them for speed on
// 2026-12-25): the Buddha's held-out PSNR, 26.02 dB against a 26 dB floor, was measured with
// them, and the fill they give on a real object was not measured without.
constexpr int kObjectGeometricFarDirections = 4;

// The depth stage's settings for this capture; `record` (optional) gets those that differ
// from the stage's defaults, for run.json and the stage's up-to-date check.
DepthStageOptions CaptureDepthOptions(const RunContext& c, nlohmann::json* record = nullptr) {
  nlohmann::json j = {{"max_image_size", c.o.max_image_size}};
  DepthStageOptions d;
  d.workspace = c.o.workspace;
  d.max_image_size = c.o.max_image_size;
  if (!FileExists(c.at("landmarks3d.txt"))) {  // an object capture
    d.patch_match.window_radius = kObjectWindowRadius;
    d.patch_match.window_step = kObjectWindowStep;
    d.patch_match.max_cost = kObjectMaxCost;
    d.patch_match.geometric_far_directions = kObjectGeometricFarDirections;
    d.align_window_radius = kObjectWindowRadius;
    j["window_radius"] = kObjectWindowRadius;
    j["geometric_far_directions"] = kObjectGeometricFarDirections;
    j["align_window_radius"] = kObjectWindowRadius;
    j["window_step"] = kObjectWindowStep;
    j["max_cost"] = kObjectMaxCost;
  }
  if (c.o.IsVideo()) {
    // A video's keyframes lie a few degrees apart: 6 sources reach as far as 4 do in a
    // photo capture (40 keyframes over 180 degrees: the fused error median 0.33 -> 0.28 mm).
    d.patch_match.num_sources = kVideoDepthSources;
    d.patch_match.best_k = kVideoBestK;
    j["sources"] = kVideoDepthSources;
    j["best_k"] = kVideoBestK;
  }
  if (record) *record = std::move(j);
  return d;
}

std::string RunFrames(RunContext& c) {
  FramesStageOptions f;
  f.video_path = c.o.images_dir;
  f.out_dir = c.at("frames");
  f.frames_json = c.at("frames.json");
  f.model_path = c.model_path;
  f.keyframes.frames = c.o.video_frames;
  const FramesSummary s = RunFramesStage(f);
  return StrCat("ran: ", s.chosen, " keyframes of ", s.decoded, " frames (", s.blurred,
                " blurred)");
}

std::string RunCalibrate(RunContext& c) {
  CalibrationOptions options;
  options.images_dir = c.o.calibration_dir;
  const CalibrationResult r = RunCalibration(options);
  CreateDirs(c.at("calibration"));
  WriteFileAtomic(c.at("calibration/camera.json"), r.ToJson(options).dump(2) + "\n");
  return "";
}

// Splits all cameras into those the reconstruction sees (WS/sparse, without the held-out
// views' observations) and the held-out ones (WS/eval/cameras_holdout).
void SplitHeldOut(const RunContext& c) {
  const SparseModel all = ReadSparseModel(c.at("sparse"));
  WriteSparseModelText(all, c.at("eval/cameras_all"));
  const std::vector<std::string> out = HoldoutNames(all, c.o.holdout);
  const std::set<std::string> out_set(out.begin(), out.end());
  SparseModel kept = all, held = all;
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
  if (fs::exists(c.at("sparse/cameras.bin"))) {
    for (const char* f : {"cameras.bin", "images.bin", "points3D.bin"}) {
      fs::remove(c.at(std::string("sparse/") + f));
    }
  }
  WriteSparseModelText(kept, c.at("sparse"));
  held.points3D.clear();
  for (auto& [id, image] : held.images) image.points2D.clear();
  WriteSparseModelText(held, c.at("eval/cameras_holdout"));
}

// The rig's fixed cameras: an earlier workspace's (every view, held-out ones too) or a COLMAP
// model's, without their points (they belong to another subject).
SparseModel ReadRig(const std::string& rig) {
  SparseModel model;
  if (FileExists(JoinPath(rig, "eval/cameras_all/cameras.txt"))) {
    model = ReadSparseModelText(JoinPath(rig, "eval/cameras_all"));
  } else if (DirExists(JoinPath(rig, "sparse"))) {
    model = ReadSparseModel(JoinPath(rig, "sparse"));
  } else {
    model = ReadSparseModel(rig);
  }
  if (model.images.empty()) ThrowError("rig: '", rig, "' has no cameras.");
  model.points3D.clear();
  for (auto& [id, image] : model.images) image.points2D.clear();
  return model;
}

// Rig mode: this capture's photos take the rig's cameras of the same name (the extension may
// differ); photos without one are an error, cameras without a photo are left out.
std::string RigCameras(RunContext& c) {
  const RunOptions& o = c.o;
  const SparseModel rig = ReadRig(o.cameras_from);
  std::map<std::string, const Image*> by_stem;
  for (const auto& [id, image] : rig.images) by_stem[FileStem(image.name)] = &image;
  SparseModel model;
  model.cameras = rig.cameras;
  std::vector<std::string> unmatched;
  for (const std::string& path : ListImages(o.PhotosDir())) {
    const std::string photo = fs::path(path).filename().string();
    const auto it = by_stem.find(FileStem(photo));
    if (it == by_stem.end()) {
      unmatched.push_back(photo);
      continue;
    }
    Image image = *it->second;
    image.name = photo;
    model.images[image.image_id] = image;
    by_stem.erase(it);
  }
  if (!unmatched.empty()) {
    std::string names, cameras;
    for (const auto& n : unmatched) names += (names.empty() ? "" : ", ") + n;
    for (const auto& [id, image] : rig.images) {
      if (cameras.size() < 60) cameras += (cameras.empty() ? "" : ", ") + image.name;
    }
    ThrowError("rig: ", unmatched.size() == 1 ? "photo " : "photos ", names, " in '", o.PhotosDir(),
               "' match no camera of the rig '", o.cameras_from, "' by name (it has ", cameras,
               "...); name each photo as its rig camera.");
  }
  if (model.images.size() < 3) {
    ThrowError("rig: only ", model.images.size(), " photos in '", o.PhotosDir(),
               "' match cameras of the rig '", o.cameras_from, "'; at least 3 are needed.");
  }
  if (!by_stem.empty()) {
    LogWarning("rig: ", by_stem.size(), " of ", rig.images.size(),
               " rig cameras have no photo in this capture (e.g. ", by_stem.begin()->second->name,
               "); they are left out");
  }
  const std::string rig_dir = c.at("rig_cameras");
  EnsureWritableDir(rig_dir);
  WriteSparseModelText(model, rig_dir);
  ImportOptions im;
  im.workspace = o.workspace;
  im.images_dir = o.PhotosDir();
  im.colmap_dir = rig_dir;
  im.triangulate = "always";
  // A rig camera whose photo contradicts the others has moved: an error, never left out.
  im.inconsistent_is_error = true;
  RunImport(im);
  return StrCat("ran: ", model.images.size(), " cameras of the rig ", o.cameras_from,
                " (no structure from motion)");
}

std::string RunCameras(RunContext& c) {
  const RunOptions& o = c.o;
  std::string note;
  std::error_code ec;
  fs::remove(c.at("pose_sources.json"), ec);
  if (o.IsRig()) {
    note = RigCameras(c);
  } else if (o.cameras_from == "import") {
    ImportOptions im;
    im.workspace = o.workspace;
    im.images_dir = o.PhotosDir();
    im.drop_views_without_photos = true;
    im.max_image_size = o.max_image_size;  // the sizes sfm would give
    if (FileExtensionLower(o.import_path) == ".json") {
      im.transforms_path = o.import_path;
    } else {
      im.colmap_dir = o.import_path;
    }
    RunImport(im);
  } else {
    SfmOptions s;
    s.images_dir = o.PhotosDir();
    s.workspace = o.workspace;
    if (o.IsVideo()) {
      // Keyframes in time order a few degrees apart: each overlaps its next 8 (about 35
      // degrees at 40 over 180), far fewer pairs than all of them.
      s.matcher = "sequential";
      s.sequential_overlap = 8;
      s.sequential_quadratic = false;
    }
    s.camera_json = c.camera_json;
    s.max_image_size = o.max_image_size;
    s.face.model_path = c.model_path;
    s.init = o.sfm_init;
    s.face.expression_change = o.expression_change;
    s.face.min_expression_gain = o.min_expression_gain;
    const SfmSummary r = RunSfm(s);
    if (r.registered < 3) {
      ThrowError("run: structure from motion registered ", r.registered, " of ", r.images,
                 " photos; at least 3 are needed.");
    }
    // Where each pose came from, for the report.
    const nlohmann::json sources = {{"method", r.method},
                                    {"colmap_registered", r.colmap_registered},
                                    {"matcher", r.matcher},
                                    {"pairs_matched", r.pairs_matched},
                                    {"colmap_failure", r.colmap_failure},
                                    {"face_rejected", r.face_rejected},
                                    {"exif_focal_35mm", r.exif_focal_35mm},
                                    {"face_step_deg", r.face_step_deg},
                                    {"two_view_tracks", r.two_view_tracks},
                                    {"focal_from_face", r.focal_from_face},
                                    {"face_expression_gain", r.face.expression_gain},
                                    {"face_expression_kept", r.face.expression_kept},
                                    {"face_landmarks_only", r.face.landmarks_only},
                                    {"colmap_skipped", r.colmap_skipped},
                                    {"exif_focal", r.exif_note},
                                    {"views", r.source},
                                    {"unregistered", r.unregistered},
                                    {"why_unregistered", r.why_unregistered},
                                    {"left_out", r.left_out},
                                    {"duplicates", r.duplicates},
                                    {"misplaced", r.misplaced},
                                    {"turned_deg", r.turned_deg}};
    WriteFileAtomic(c.at("pose_sources.json"), sources.dump(2) + "\n");
    if (r.method != "colmap") {
      note =
          StrCat("ran: face-aware recovery, ", r.face.from_landmarks.size(),
                 " views from landmarks, ", r.face.from_features.size(), " from features",
                 o.sfm_init == "landmarks"   ? std::string(" (COLMAP not run)")
                 : !r.colmap_skipped.empty() ? StrCat(" (COLMAP not run: ", r.colmap_skipped, ")")
                                             : StrCat("; COLMAP registered ", r.colmap_registered));
    }
  }
  SplitHeldOut(c);
  return note;
}

std::string RunLandmarks(RunContext& c) {
  LandmarksStageOptions l;
  l.workspace = c.o.workspace;
  l.check_cameras = c.o.IsRig();
  LandmarksSummary s;
  try {
    s = RunLandmarksStage(l);
  } catch (const Error& e) {
    // No face, or a face in too few photos (a statue, a turned-away head): the capture is
    // reconstructed as an object.
    std::error_code ec;
    fs::remove(c.at("landmarks3d.txt"), ec);
    LogWarning("run: ", e.what(), " Reconstructing it as an object.");
    return "skipped: no face capture (an object is reconstructed)";
  }
  std::vector<std::string> moved;
  double worst = 0, typical_max = 0;
  for (const LandmarkCameraCheck& m : s.camera_checks) {
    if (m.moved) {
      moved.push_back(m.name);
      worst = std::max(worst, m.median_px);
    } else if (m.landmarks > 0) {
      typical_max = std::max(typical_max, m.median_px);
    }
  }
  if (!moved.empty()) {
    std::error_code ec;
    fs::remove(c.at("landmarks3d.txt"), ec);
    std::string names;
    for (const auto& n : moved) names += (names.empty() ? "" : ", ") + n;
    ThrowError("rig: the camera", moved.size() == 1 ? " of " : "s of ", names,
               moved.size() == 1 ? " has" : " have", " moved since the rig '", c.o.cameras_from,
               "' was calibrated: the face's landmarks lie up to ", FormatFixed(worst, 1),
               " px (median) from where the other cameras put them (", FormatFixed(typical_max, 1),
               " px at most for the others; see camera_check.json); recalibrate the rig or "
               "leave ",
               moved.size() == 1 ? "that photo" : "those photos", " out.");
  }
  return "";
}

std::string NeedsLandmarks(const RunContext& c) {
  return FileExists(c.at("landmarks3d.txt")) ? "" : "no landmarks";
}

std::string RunMask(RunContext& c) {
  MaskStageOptions m;
  m.workspace = c.o.workspace;
  m.model_path = c.model_path;
  m.model_region = c.o.depth_mask_region;
  const MaskSummary s = RunMaskStage(m);
  return s.from_model || c.model_path.empty()
             ? ""
             : "ran: landmark hull (the model could not be fitted)";
}

std::string HoldoutApplies(const RunContext& c) {
  std::error_code ec;
  fs::remove_all(c.at("eval/masks"), ec);  // never measure with an earlier run's masks
  if (!c.o.eval_masks_dir.empty()) return "--eval-masks given";
  if (c.HeldOut().empty()) return "no held-out views (--holdout)";
  return "";
}

// Evaluation masks of the held-out photos, from their cameras and what the other views give
// (3D landmarks, or sparse points), never from the reconstruction being measured: face masks
// where the held-out view sees the face; the subject's GrabCut mask where it does not (or
// without landmarks); the whole photo where neither can be made.
std::string RunHoldout(RunContext& c) {
  SparseModel rest = ReadSparseModelText(c.at("eval/cameras_holdout"));
  const auto has_mask = [&](const Image& image) {
    const std::string path = c.at("eval/masks/" + FileStem(image.name) + ".png");
    return FileExists(path) && cv::countNonZero(ReadGrayImage(path)) > 0;
  };
  const auto drop_masked = [&]() {
    for (auto it = rest.images.begin(); it != rest.images.end();) {
      it = has_mask(it->second) ? rest.images.erase(it) : std::next(it);
    }
  };
  const size_t total = rest.images.size();
  if (FileExists(c.at("landmarks3d.txt"))) {
    MaskStageOptions m;
    m.workspace = c.o.workspace;
    m.model_path = c.model_path;
    m.model_region = "face_narrow";  // the measured region, whatever the depth maps covered
    m.sparse_dir = c.at("eval/cameras_holdout");
    m.out_dir = c.at("eval/masks");
    m.require_any = false;
    RunMaskStage(m);
    drop_masked();
  }
  const size_t faces = total - rest.images.size();
  if (!rest.images.empty()) {
    WriteSubjectMasks(ReadSparseModelText(c.at("eval/cameras_all")), rest,
                      ReadSparseModel(c.at("sparse")), c.at("images"), c.at("eval/masks"));
    drop_masked();
  }
  const size_t whole = rest.images.size();
  for (const auto& [id, image] : rest.images) {
    const Camera& camera = rest.CameraOf(image);
    CreateDirs(c.at("eval/masks"));
    WriteImage(c.at("eval/masks/" + FileStem(image.name) + ".png"),
               cv::Mat(camera.height, camera.width, CV_8U, cv::Scalar(255)));
  }
  return StrCat("ran: ", faces, " face masks, ", total - faces - whole,
                " subject masks (GrabCut from sparse points), ", whole, " whole photos");
}

std::string RunDepth(RunContext& c) {
  RunDepthStage(CaptureDepthOptions(c));
  return "";
}

std::string RunFuse(RunContext& c) {
  FusionOptions f;
  f.workspace = c.o.workspace;
  RunFusion(f);
  return "";
}

std::string FitApplies(const RunContext& c) {
  if (c.model_path.empty()) {
    std::error_code ec;
    fs::remove(c.at("fused_regularized.ply"), ec);  // from an earlier run with a model
    return "no face model (--no-model, or none found)";
  }
  return NeedsLandmarks(c);
}

std::string RunFit(RunContext& c) {
  FitStageOptions f;
  f.workspace = c.o.workspace;
  f.model_path = c.model_path;
  RunFitStage(f);
  return "";
}

std::string RunMesh(RunContext& c) {
  if (!c.o.executable.empty()) {
    // CGAL's reconstructions break ties by heap address, so the mesh depends on the
    // allocations made before it. A fresh process that sees the same arguments whatever the
    // workspace's path (it runs inside it) makes that history, and so the mesh, reproducible.
    CreateDirs(c.at("logs"));
    ProcessOptions p;
    p.log_path = c.at("logs/mesh.log");
    p.working_directory = c.o.workspace;
    // --no-record: the stage's entry in run.json is this process's, with the child's peak
    // memory (PeakMemoryMiB), once.
    const int status =
        RunProcess({c.o.executable, "mesh", "--workspace", ".", "--no-record"}, p);
    if (status != 0) {
      ThrowError("run: the mesh stage failed (exit status ", status, "); see '", p.log_path, "'.");
    }
    return "";
  }
  MeshStageOptions m;
  m.workspace = c.o.workspace;
  RunMeshStage(m);
  return "";
}

std::string RunTexture(RunContext& c) {
  TextureStageOptions t;
  t.workspace = c.o.workspace;
  RunTextureStage(t);
  return "";
}

std::string NeedsHeldOut(const RunContext& c) {
  return c.HeldOut().empty() ? "no held-out views (--holdout)" : "";
}

// The held-out cameras, with the focal lengths `depth --refine-focal` refined on the other
// views where it did (the same cameras; the mesh is the size those give it): a copy in
// eval/cameras_rendered, else eval/cameras_holdout itself.
std::string RenderedCameras(const RunContext& c) {
  if (!FileExists(c.at("dense/sparse/cameras.txt"))) return c.at("eval/cameras_holdout");
  const SparseModel sparse = ReadSparseModel(c.at("sparse"));
  const std::map<int, double> scales =
      FocalScales(sparse, ReadSparseModelText(c.at("dense/sparse")));
  if (scales.empty()) return c.at("eval/cameras_holdout");
  SparseModel held = ReadSparseModelText(c.at("eval/cameras_holdout"));
  for (const auto& [id, scale] : scales) {
    const auto camera = held.cameras.find(id);
    if (camera == held.cameras.end() || camera->second.params != sparse.cameras.at(id).params) {
      continue;
    }
    ScaleFocalLength(scale, &camera->second);
    LogInfo("render: the held-out views of camera ", id, " with its focal length as refined (",
            100 * (scale - 1), " %)");
  }
  WriteSparseModelText(held, c.at("eval/cameras_rendered"));
  return c.at("eval/cameras_rendered");
}

std::string RunRenders(RunContext& c) {
  const std::string cameras = RenderedCameras(c);
  for (RendererType type : {RendererType::kEmbree, RendererType::kOSMesa}) {
    RenderCommandOptions r;
    r.mesh_path = c.at("texture/face.obj");
    r.sparse_dir = cameras;
    r.out_dir = c.at(std::string("eval/renders_") + RendererTypeName(type));
    r.renderer = type;
    r.render.unlit = true;  // the texture holds the photos' shading
    RunRender(r);
  }
  return "";
}

std::string RunEvalStage(RunContext& c) {
  const RunOptions& o = c.o;
  const std::vector<std::string> holdout = c.HeldOut();
  if (!holdout.empty()) {
    for (const char* name : {"embree", "osmesa"}) {
      EvalCommandOptions e;
      e.photos_dir = c.at("images");
      e.renders_dir = c.at(std::string("eval/renders_") + name);
      e.masks_dir = o.eval_masks_dir;
      if (e.masks_dir.empty() && DirExists(c.at("eval/masks"))) e.masks_dir = c.at("eval/masks");
      e.holdout = holdout;
      e.out_json = c.at(std::string("eval/images_") + name + ".json");
      c.report[std::string("images_") + name] = RunEval(e)["images"];
    }
    c.report["images"] = c.report["images_embree"];
  }
  if (!o.reference_mesh.empty()) {
    EvalCommandOptions e;
    e.reference_mesh = o.reference_mesh;
    e.target = c.at("mesh/mesh.ply");
    e.cameras_dir = c.at("eval/cameras_all");
    if (!o.reference_cameras.empty()) {
      e.cameras_dir = o.reference_cameras;
      // Camera centres fix the frame to about their own error (a millimetre for cameras
      // recovered from the photos); the surface then fixes it to the reference's.
      e.align = "cameras+icp";
      e.estimated_cameras_dir = c.at("eval/cameras_all");
    }
    e.out_json = c.at("eval/geometry.json");
    c.report["geometry"] = RunEval(e)["geometry"];
  }
  return "";
}

// The report is written after the loop (it lists every stage's status).
std::string RunReportStage(RunContext&) { return ""; }

// The pipeline, in order: the one place a stage is declared.
const std::vector<StageSpec>& Stages() {
  static const std::vector<StageSpec> stages = {
      {"frames", "keyframes of a video (sharp, spread over the walk) -> frames/, frames.json",
       [](const RunContext& c) -> nlohmann::json {
         return {{"video", c.o.images_dir}, {"frames", c.o.video_frames}, {"model", c.model_path}};
       },
       [](const RunContext& c) -> Paths { return {c.o.images_dir}; },
       [](const RunContext& c) -> Paths {
         return {c.at("frames.json"), c.at("frames")};
       },
       [](const RunContext& c) -> std::string {
         return c.o.IsVideo() ? "" : "photos, not a video";
       },
       RunFrames},
      {"calibrate", "chessboard photos (--calibration) -> calibration/camera.json",
       [](const RunContext& c) -> nlohmann::json {
         return {{"dir", c.o.calibration_dir}};
       },
       [](const RunContext& c) -> Paths { return {c.o.calibration_dir}; },
       [](const RunContext& c) -> Paths { return {c.at("calibration/camera.json")}; },
       [](const RunContext& c) -> std::string {
         return c.o.calibration_dir.empty() ? "no chessboard photos given" : "";
       },
       RunCalibrate},
      {"cameras", "structure from motion (or --import) -> sparse/, eval/cameras_holdout/",
       [](const RunContext& c) -> nlohmann::json {
         return {{"from", c.o.cameras_from},
                 {"import", c.o.import_path},
                 {"camera", c.camera_json},
                 {"holdout", c.o.holdout},
                 {"model", c.model_path},
                 {"init", c.o.sfm_init},
                 {"expression_change", c.o.expression_change},
                 {"min_expression_gain", c.o.min_expression_gain}};
       },
       [](const RunContext& c) -> Paths {
         if (c.o.IsRig()) return {c.o.PhotosDir(), c.o.cameras_from};
         return {c.o.PhotosDir()};
       },
       [](const RunContext& c) -> Paths {
         return {c.at("sparse/cameras.txt"), c.at("eval/cameras_all/cameras.txt")};
       },
       Applies, RunCameras},
      {"landmarks", "68 face landmarks per view, triangulated -> landmarks3d.txt",
       [](const RunContext& c) -> nlohmann::json {
         return {{"check_cameras", c.o.IsRig()}};
       },
       [](const RunContext& c) -> Paths { return {c.at("sparse")}; },
       [](const RunContext& c) -> Paths { return {c.at("landmarks3d.txt")}; }, Applies,
       RunLandmarks},
      {"mask", "face masks from the model's face region or the landmark hull -> masks/",
       [](const RunContext& c) -> nlohmann::json {
         return {{"model", c.model_path}, {"region", c.o.depth_mask_region}};
       },
       [](const RunContext& c) -> Paths { return {c.at("landmarks3d.txt")}; },
       [](const RunContext& c) -> Paths { return {c.at("masks")}; }, NeedsLandmarks, RunMask},
      {"holdout", "evaluation masks of the held-out photos -> eval/masks/",
       [](const RunContext& c) -> nlohmann::json {
         // "subject": how masks without a face are made (a change remakes them).
         return {{"model", c.model_path},
                 {"masks", c.o.eval_masks_dir},
                 {"subject", "grabcut, visual hull"}};
       },
       [](const RunContext& c) -> Paths {
         return {c.at("eval/cameras_holdout"), c.at("landmarks3d.txt"), c.at("sparse")};
       },
       [](const RunContext& c) -> Paths { return {c.at("eval/masks")}; }, HoldoutApplies,
       RunHoldout},
      {"depth", "PatchMatch depth and normal maps -> dense/stereo/",
       [](const RunContext& c) -> nlohmann::json {
         nlohmann::json j;
         CaptureDepthOptions(c, &j);
         return j;
       },
       [](const RunContext& c) -> Paths {
         return {c.at("sparse"), c.at("masks"), c.at("landmarks3d.txt")};
       },
       [](const RunContext& c) -> Paths { return {c.at("dense/stereo/fusion.cfg")}; }, Applies,
       RunDepth},
      {"fuse", "consistent depths fused into a point cloud -> fused.ply", NoOptions,
       [](const RunContext& c) -> Paths { return {c.at("dense/stereo/fusion.cfg")}; },
       [](const RunContext& c) -> Paths { return {c.at("fused.ply")}; }, Applies, RunFuse},
      {"fit", "3DMM fit, regularized cloud, metric scale -> fit/, fused_regularized.ply",
       [](const RunContext& c) -> nlohmann::json {
         return {{"model", c.model_path}};
       },
       [](const RunContext& c) -> Paths {
         return {c.at("fused.ply"), c.at("landmarks3d.txt")};
       },
       [](const RunContext& c) -> Paths { return {c.at("fit/fit.json")}; }, FitApplies, RunFit},
      {"mesh", "CGAL surface of the cloud -> mesh/mesh.ply", NoOptions,
       [](const RunContext& c) -> Paths {
         return {c.at("fused.ply"), c.at("fused_regularized.ply")};
       },
       [](const RunContext& c) -> Paths { return {c.at("mesh/mesh.ply")}; }, Applies, RunMesh},
      {"texture", "multi-view texture atlas -> texture/face.{obj,png,glb}", NoOptions,
       [](const RunContext& c) -> Paths {
         return {c.at("mesh/mesh.ply"), c.at("fit/face_3dmm.obj")};
       },
       [](const RunContext& c) -> Paths {
         return {c.at("texture/face.obj"), c.at("texture/face.glb")};
       },
       Applies, RunTexture},
      {"render", "the held-out views rendered (Embree, OSMesa) -> eval/renders_*/", NoOptions,
       [](const RunContext& c) -> Paths {
         return {c.at("texture/face.obj"), c.at("eval/cameras_holdout"), c.at("dense/sparse")};
       },
       [](const RunContext& c) -> Paths {
         return {c.at("eval/renders_embree"), c.at("eval/renders_osmesa")};
       },
       NeedsHeldOut, RunRenders},
      {"eval", "held-out PSNR / SSIM / coverage, geometry against --reference", NoOptions, NoPaths,
       NoPaths, Applies, RunEvalStage},
      {"report", "figures and the page -> eval/report.{json,html}", NoOptions, NoPaths, NoPaths,
       Applies, RunReportStage},
  };
  return stages;
}

bool UpToDate(const StageSpec& s, const RunContext& c, const nlohmann::json& state) {
  const Paths outputs = s.outputs(c);
  if (outputs.empty() || !state.contains(s.name)) return false;
  if (state[s.name].value("options", "") != s.options(c).dump()) return false;
  for (const auto& o : outputs) {
    if (!FileExists(o) && !DirExists(o)) return false;
  }
  const auto oldest = OldestOutputTime(outputs);
  for (const auto& i : s.inputs(c)) {
    if (NewestTime(i) > oldest) return false;
  }
  return true;
}

}  // namespace

const std::vector<std::string>& PipelineStages() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const StageSpec& s : Stages()) n.push_back(s.name);
    return n;
  }();
  return names;
}

std::string PipelineStagesHelp() {
  std::string help = "Stages, in order (--from / --to):\n";
  for (const StageSpec& s : Stages()) {
    const std::string name = s.name;
    help += StrCat("  ", name, std::string(name.size() < 11 ? 11 - name.size() : 1, ' '), s.summary,
                   "\n");
  }
  return help;
}

void RunOptions::CheckExpression() const {
  FaceSfmOptions face;
  face.expression_change = expression_change;
  face.min_expression_gain = min_expression_gain;
  face.CheckExpression();
}

void RunOptions::Check() const {
  if (workspace.empty()) ThrowError("run needs --workspace.");
  if (images_dir.empty()) ThrowError("run needs the folder of photos (or a video).");
  if (sfm_init != "auto" && sfm_init != "colmap" && sfm_init != "landmarks") {
    ThrowError("--sfm-init must be auto, colmap or landmarks, not '", sfm_init, "'.");
  }
  if (!DirExists(images_dir) && !IsVideo()) {
    ThrowError(
        FileExists(images_dir)
            ? StrCat(
                  "run: '", images_dir,
                  "' is neither a folder of photos nor a video (.mp4 .mov .m4v .avi .mkv .webm).")
            : StrCat("run: the photo folder '", images_dir, "' does not exist."));
  }
  if (IsVideo() && (cameras_from == "import" || IsRig())) {
    ThrowError(
        "run: --cameras-from import or a rig takes photos named as its cameras; a video's "
        "keyframes are "
        "chosen by the run.");
  }
  if (video_frames < 3) ThrowError("--frames must be at least 3, not ", video_frames, ".");
  if (IsRig() && !DirExists(cameras_from)) {
    ThrowError(
        "--cameras-from must be colmap, import, or a rig's cameras (an earlier workspace or "
        "a COLMAP model folder); '",
        cameras_from, "' is none of these.");
  }
  if (cameras_from == "import" && import_path.empty()) {
    ThrowError("--cameras-from import needs --import (a COLMAP model folder or transforms.json).");
  }
  if (holdout < 0 || holdout == 1) ThrowError("--holdout must be 0 (none) or at least 2.");
  // Recovered cameras are in a frame of their own: measured there, a surface's every point
  // lies far from the reference (wrong figures, and the distance queries crawl).
  if (!reference_mesh.empty() && reference_cameras.empty() && cameras_from == "colmap") {
    ThrowError("run: --reference with cameras recovered from the photos needs "
               "--reference-cameras DIR (the reference's own cameras, which align the "
               "reconstruction's frame to it).");
  }
  CheckExpression();
  if (!IsModelRegionName(depth_mask_region)) {
    ThrowError("--depth-mask-region must be face, face_narrow or head_and_neck, not '",
               depth_mask_region, "'.");
  }
  const auto& stages = PipelineStages();
  for (const std::string* s : {&from_stage, &to_stage}) {
    if (!s->empty() && std::find(stages.begin(), stages.end(), *s) == stages.end()) {
      std::string names;
      for (const auto& n : stages) names += (names.empty() ? "" : ", ") + n;
      ThrowError("Unknown stage '", *s, "'; stages are ", names, ".");
    }
  }
}

std::string StatusOfStage(const RunSummary& summary, const std::string& stage) {
  for (const auto& st : summary.stages) {
    if (st.name == stage) return st.status;
  }
  return "";
}

bool RunOptions::IsRig() const { return cameras_from != "colmap" && cameras_from != "import"; }

bool RunOptions::IsVideo() const {
  return FileExists(images_dir) && !DirExists(images_dir) && IsVideoPath(images_dir);
}

std::string RunOptions::PhotosDir() const {
  return IsVideo() ? JoinPath(workspace, "frames") : images_dir;
}

RunSummary RunPipeline(const RunOptions& o) {
  o.Check();
  EnsureWritableDir(o.workspace);
  // A run killed while writing leaves its temporary files (NAME.tmp.PID.N, never read): gone.
  {
    std::error_code ec;
    std::vector<fs::path> stale;
    for (const auto& e : fs::recursive_directory_iterator(o.workspace, ec)) {
      if (e.is_regular_file(ec) &&
          e.path().filename().string().find(".tmp.") != std::string::npos) {
        stale.push_back(e.path());
      }
    }
    for (const auto& p : stale) fs::remove(p, ec);
  }
  RunContext c{o, ResolveModelPath(o.model_path), o.camera_json};
  if (!o.calibration_dir.empty()) c.camera_json = c.at("calibration/camera.json");
  const nlohmann::json versions = BuildVersions();
  const nlohmann::json run_options = {{"images", o.images_dir},
                                      {"video_frames", o.video_frames},
                                      {"calibration", o.calibration_dir},
                                      {"camera", o.camera_json},
                                      {"cameras_from", o.cameras_from},
                                      {"import", o.import_path},
                                      {"model", c.model_path},
                                      {"holdout", o.holdout},
                                      {"reference", o.reference_mesh},
                                      {"max_image_size", o.max_image_size}};

  // Which stages this call may run.
  const auto& names = PipelineStages();
  const auto index_of = [&](const std::string& n, size_t fallback) {
    const auto it = std::find(names.begin(), names.end(), n);
    return it == names.end() ? fallback : static_cast<size_t>(it - names.begin());
  };
  const size_t first = index_of(o.from_stage, 0), last = index_of(o.to_stage, names.size() - 1);
  const std::string state_path = c.at("run_state.json");
  nlohmann::json state = FileExists(state_path)
                             ? nlohmann::json::parse(ReadFileToString(state_path), nullptr, false)
                             : nlohmann::json::object();
  if (state.is_discarded()) state = nlohmann::json::object();
  RunSummary summary;
  for (size_t i = 0; i < Stages().size(); ++i) {
    const StageSpec& s = Stages()[i];
    StageStatus st{s.name, "", 0};
    if (i < first || i > last) {
      st.status = "skipped: outside --from/--to";
      summary.stages.push_back(st);
      continue;
    }
    if (!o.force && UpToDate(s, c, state)) {
      st.status = "up to date";
      LogInfo("run: ", s.name, " is up to date");
      summary.stages.push_back(st);
      continue;
    }
    const std::string reason = s.skip(c);
    if (!reason.empty()) {
      st.status = "skipped: " + reason;
      LogInfo("run: ", s.name, " skipped: ", reason);
      summary.stages.push_back(st);
      continue;
    }
    LogInfo("run: ", s.name);
    StageTimer timer(s.name);
    const std::string result = s.run(c);
    const nlohmann::json record = timer.Stop();
    st.seconds = record.value("wall_s", 0.0);
    st.status = result.empty() ? "ran" : result;
    AppendRunRecord(o.workspace, versions, run_options, record);
    if (result.rfind("skipped", 0) != 0) {
      state[s.name] = {{"options", s.options(c).dump()}};
      WriteFileAtomic(state_path, state.dump(2) + "\n");
    }
    summary.stages.push_back(st);
  }
  summary.report = c.report;
  if (last >= index_of("report", 0)) {
    summary.report = WriteRunReport({o.workspace, &o, summary.stages, c.report});
    summary.report_path = c.at("eval/report.json");
  }
  return summary;
}

}  // namespace facemvs
