#include <algorithm>
#include <filesystem>
#include <map>
#include <opencv2/imgproc.hpp>
#include <set>

#include "facemvs/core/camera_json.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/core/transforms_io.h"
#include "facemvs/pipeline/commands.h"
#include "facemvs/sfm/sfm.h"

namespace facemvs {
namespace fs = std::filesystem;
namespace {

// Shrinks the cameras whose longer side exceeds max_image_size and scales the 2D points of
// their images alike; returns the scale (x, y) of each camera it changed.
std::map<int, Eigen::Vector2d> ResizeCameras(int max_image_size, SparseModel* model) {
  std::map<int, Eigen::Vector2d> factor;
  for (auto& [id, camera] : model->cameras) {
    const Camera small = ShrinkCamera(camera, max_image_size);
    if (small.width == camera.width && small.height == camera.height) continue;
    factor[id] = {static_cast<double>(small.width) / camera.width,
                  static_cast<double>(small.height) / camera.height};
    camera = small;
  }
  for (auto& [id, image] : model->images) {
    const auto f = factor.find(image.camera_id);
    if (f == factor.end()) continue;
    for (Point2D& p : image.points2D) p.xy = p.xy.cwiseProduct(f->second);
  }
  return factor;
}

}  // namespace

void ImportOptions::Check() const {
  if (workspace.empty()) ThrowError("import needs --workspace.");
  if (colmap_dir.empty() == transforms_path.empty()) {
    ThrowError("import needs exactly one of --colmap DIR or --transforms FILE.");
  }
  if (drop_views_without_photos && images_dir.empty()) {
    ThrowError("import: leaving out the views without photos needs the folder of photos.");
  }
  if (max_image_size != 0 && max_image_size < 64) {
    ThrowError("import: --max-image-size must be 0 (keep the photos' size) or at least 64.");
  }
  if (triangulate != "auto" && triangulate != "always" && triangulate != "never") {
    ThrowError("--triangulate must be auto, always or never, not '", triangulate, "'.");
  }
  triangulation.Check();
}

int RunImport(const ImportOptions& o) {
  o.Check();
  SparseModel model;
  std::vector<std::string> sources;  // where each image's photo is
  if (!o.colmap_dir.empty()) {
    model = ReadSparseModel(o.colmap_dir);
    for (const auto& [id, image] : model.images) {
      sources.push_back(o.images_dir.empty() ? "" : JoinPath(o.images_dir, image.name));
    }
  } else {
    std::vector<std::string> paths;
    model = ReadTransformsJson(o.transforms_path, &paths);
    const std::string base = ParentPath(o.transforms_path);
    for (const std::string& p : paths) {
      sources.push_back(o.images_dir.empty()
                            ? (fs::path(p).is_absolute() ? p : JoinPath(base, p))
                            : JoinPath(o.images_dir, fs::path(p).filename().string()));
    }
  }
  if (model.images.empty()) ThrowError("The imported model has no images.");
  if (o.drop_views_without_photos) {
    std::set<int> missing;
    std::vector<std::string> kept_sources;
    std::string example;
    size_t k = 0;
    for (const auto& [id, image] : model.images) {
      const std::string& src = sources[k++];
      if (FileExists(src)) {
        kept_sources.push_back(src);
      } else {
        if (missing.empty()) example = image.name;
        missing.insert(id);
      }
    }
    if (kept_sources.size() < 3) {
      ThrowError("import: only ", kept_sources.size(), " of the model's ", model.images.size(),
                 " views have a photo in '", o.images_dir,
                 "' (photos are matched by the model's image names, e.g. '",
                 model.images.begin()->second.name, "'); at least 3 are needed.");
    }
    if (!missing.empty()) {
      LogWarning("import: ", missing.size(), " of the model's ", model.images.size(),
                 " views have no photo in '", o.images_dir, "' (e.g. ", example,
                 "); they are left out");
      RemoveImages(missing, &model);
      sources = kept_sources;
    }
  }
  // Every photo found is decoded and checked against its camera before anything is written.
  {
    size_t k = 0;
    for (const auto& [id, image] : model.images) {
      const std::string& src = sources[k++];
      if (src.empty() || !FileExists(src)) continue;
      const cv::Mat photo = ReadImage(src);
      const Camera& camera = model.CameraOf(image);
      if (photo.cols != camera.width || photo.rows != camera.height) {
        ThrowError("import: photo '", src, "' is ", photo.cols, "x", photo.rows,
                   " but its camera in the model is ", camera.width, "x", camera.height,
                   "; use the photos the model was made from.");
      }
    }
  }
  const std::map<int, Eigen::Vector2d> resized = ResizeCameras(o.max_image_size, &model);
  EnsureWritableDir(o.workspace);
  // Photos are copied when found; a model without photos is still useful (render, eval).
  int copied = 0;
  const std::string images = JoinPath(o.workspace, "images");
  size_t i = 0;
  for (const auto& [id, image] : model.images) {
    const std::string& src = sources[i++];
    if (src.empty() || !FileExists(src)) continue;
    CreateDirs(images);
    const std::string dst = JoinPath(images, image.name);
    const bool same_file = fs::absolute(src) == fs::absolute(dst);
    if (resized.count(image.camera_id) > 0) {
      if (same_file) {
        ThrowError("import: photo '", src, "' would be resized in place to --max-image-size ",
                   o.max_image_size, "; pass --images with a folder outside the workspace.");
      }
      const Camera& camera = model.CameraOf(image);
      cv::Mat small;
      cv::resize(ReadImage(src), small, cv::Size(camera.width, camera.height), 0, 0,
                 cv::INTER_AREA);
      WriteImage(dst, small);
    } else if (!same_file) {
      WriteFileAtomic(dst, ReadFileToString(src));
    }
    ++copied;
  }
  if (copied > 0 && copied < static_cast<int>(model.images.size())) {
    LogWarning("import: only ", copied, " of ", model.images.size(), " photos were found");
  }
  const bool all_photos = copied == static_cast<int>(model.images.size());
  if (o.triangulate == "always" && !all_photos) {
    ThrowError("import --triangulate always needs every photo of the model; pass --images with ",
               "the folder that holds them.");
  }
  if (o.triangulate == "always" || (o.triangulate == "auto" && model.points3D.empty() && all_photos)) {
    const KnownPoseTriangulationSummary t = TriangulateKnownPoses(images, o.triangulation, &model);
    if (o.inconsistent_is_error && !t.inconsistent.empty()) {
      std::string names;
      for (const auto& n : t.inconsistent) names += (names.empty() ? "" : ", ") + n;
      ThrowError("rig: the camera", t.inconsistent.size() == 1 ? " of " : "s of ", names,
                 t.inconsistent.size() == 1 ? " has" : " have",
                 " moved: the photo's features break the epipolar geometry the rig gives with "
                 "the other views; recalibrate the rig or leave ",
                 t.inconsistent.size() == 1 ? "that photo" : "those photos", " out.");
    }
    // Views whose poses contradict their photos would put their depth in the wrong place.
    std::set<int> inconsistent_ids;
    for (const auto& [id, image] : model.images) {
      if (std::find(t.inconsistent.begin(), t.inconsistent.end(), image.name) !=
          t.inconsistent.end()) {
        inconsistent_ids.insert(id);
      }
    }
    RemoveImages(inconsistent_ids, &model);
    if (!t.inconsistent.empty()) {
      std::string names;
      for (const auto& n : t.inconsistent) names += (names.empty() ? "" : ", ") + n;
      LogWarning("import: left out ", t.inconsistent.size(), " views whose cameras disagree with ",
                 "their photos (", names, "); check the model's poses or recover the cameras ",
                 "with 'facemvs sfm'");
    }
    nlohmann::json record = {{"points", t.points}, {"pairs", t.pairs}, {"matches", t.matches},
                             {"inconsistent_views", t.inconsistent}, {"seconds", t.seconds}};
    WriteFileAtomic(JoinPath(o.workspace, "import.json"), record.dump(2) + "\n");
  }
  WriteSparseModelText(model, JoinPath(o.workspace, "sparse"));
  WriteDuplicates({}, o.workspace);  // an earlier sfm's copies belong to its cameras
  return static_cast<int>(model.images.size());
}

void ExportOptions::Check() const {
  if (workspace.empty()) ThrowError("export needs --workspace.");
  if (colmap_dir.empty() == transforms_path.empty()) {
    ThrowError("export needs exactly one of --colmap DIR or --transforms FILE.");
  }
}

namespace {

// WS/sparse, or where `run` held views out of it, every camera: eval/cameras_all, as long as it
// is the model sparse/ was cut from (each of sparse/'s views in it, posed the same; a later
// sfm or import in the workspace leaves it stale).
SparseModel CamerasToExport(const std::string& workspace) {
  SparseModel sparse = ReadSparseModel(JoinPath(workspace, "sparse"));
  const std::string all_dir = JoinPath(workspace, "eval/cameras_all");
  if (!FileExists(JoinPath(all_dir, "images.txt"))) return sparse;
  SparseModel all = ReadSparseModelText(all_dir);
  if (all.images.size() <= sparse.images.size()) return sparse;
  std::map<std::string, const Image*> by_name;
  for (const auto& [id, image] : all.images) by_name[image.name] = &image;
  for (const auto& [id, image] : sparse.images) {
    const auto a = by_name.find(image.name);
    if (a == by_name.end()) return sparse;
    const Rigid3d& p = a->second->cam_from_world;
    if (p.rotation.angularDistance(image.cam_from_world.rotation) > 1e-9 ||
        (p.translation - image.cam_from_world.translation).norm() > 1e-9 ||
        !(all.CameraOf(*a->second).params == sparse.CameraOf(image).params)) {
      return sparse;
    }
  }
  LogInfo("export: the ", all.images.size() - sparse.images.size(),
          " views held out of WS/sparse are written too (from eval/cameras_all)");
  return all;
}

}  // namespace

int RunExport(const ExportOptions& o) {
  o.Check();
  SparseModel model = CamerasToExport(o.workspace);
  // Every photo with a camera out, a photo taken twice with its twin's.
  if (const int copies = AddDuplicates(ReadDuplicates(o.workspace), &model); copies > 0) {
    LogInfo("export: ", copies, " photos taken twice get the cameras of their twins");
  }
  if (!o.colmap_dir.empty()) {
    EnsureWritableDir(o.colmap_dir);
    if (o.binary) {
      WriteSparseModelBinary(model, o.colmap_dir);
    } else {
      WriteSparseModelText(model, o.colmap_dir);
    }
  } else {
    const std::string parent = ParentPath(o.transforms_path);
    if (!parent.empty()) EnsureWritableDir(parent);
    WriteTransformsJson(model, o.transforms_path);
  }
  return static_cast<int>(model.images.size());
}

}  // namespace facemvs
