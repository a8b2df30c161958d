#include "facemvs/core/transforms_io.h"

#include <Eigen/Dense>
#include <cmath>
#include <filesystem>
#include <map>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {
namespace {

// OpenGL camera axes (y up, z backwards) from OpenCV/COLMAP ones (y down, z forwards).
const Eigen::Matrix4d kFlipYZ = Eigen::Vector4d(1, -1, -1, 1).asDiagonal();

double Number(const nlohmann::json& frame, const nlohmann::json& global, const char* key,
              const std::string& where, bool required, double fallback = 0) {
  const nlohmann::json* value = nullptr;
  if (frame.contains(key)) {
    value = &frame[key];
  } else if (global.contains(key)) {
    value = &global[key];
  }
  if (!value) {
    if (required) ThrowError(where, " lacks '", key, "'; add it to the frame or the file's top level.");
    return fallback;
  }
  if (!value->is_number()) ThrowError(where, ": '", key, "' is not a number.");
  const double v = value->get<double>();
  if (!std::isfinite(v)) ThrowError(where, ": '", key, "' is not finite.");
  return v;
}

// A string setting of the frame, else of the file, else `fallback`.
std::string Text(const nlohmann::json& frame, const nlohmann::json& t, const char* key,
                 const std::string& where, const std::string& fallback) {
  const nlohmann::json* value = frame.contains(key) ? &frame[key]
                                : t.contains(key)   ? &t[key]
                                                    : nullptr;
  if (!value) return fallback;
  if (!value->is_string()) ThrowError(where, ": '", key, "' is not a string.");
  return value->get<std::string>();
}

SparseModel TransformsToModelUnchecked(const nlohmann::json& t, const std::string& source,
                                       std::vector<std::string>* file_paths);

}  // namespace

SparseModel TransformsToModel(const nlohmann::json& t, const std::string& source,
                              std::vector<std::string>* file_paths) {
  // Every field is checked by type below; a JSON type error that still escapes is reported as
  // malformed input, not as a crash.
  try {
    return TransformsToModelUnchecked(t, source, file_paths);
  } catch (const nlohmann::json::exception& e) {
    ThrowError("'", source, "' is not a valid nerfstudio transforms.json (", e.what(), ").");
  }
}

namespace {

SparseModel TransformsToModelUnchecked(const nlohmann::json& t, const std::string& source,
                                       std::vector<std::string>* file_paths) {
  if (!t.is_object() || !t.contains("frames") || !t["frames"].is_array() || t["frames"].empty()) {
    ThrowError("'", source, "' has no 'frames' list; it is not a nerfstudio transforms.json.");
  }
  SparseModel model;
  std::map<std::vector<double>, int> camera_ids;
  int image_id = 0;
  for (const auto& frame : t["frames"]) {
    ++image_id;
    const std::string where = StrCat("'", source, "' frame ", image_id);
    if (!frame.is_object()) ThrowError(where, " is not a JSON object.");
    if (!frame.contains("file_path") || !frame["file_path"].is_string()) {
      ThrowError(where, " lacks 'file_path'.");
    }
    const std::string model_name = Text(frame, t, "camera_model", where, "OPENCV");
    Intrinsics k;
    k.fx = Number(frame, t, "fl_x", where, true);
    k.fy = Number(frame, t, "fl_y", where, model_name != "SIMPLE_PINHOLE", k.fx);
    k.cx = Number(frame, t, "cx", where, true);
    k.cy = Number(frame, t, "cy", where, true);
    const double w = Number(frame, t, "w", where, true), h = Number(frame, t, "h", where, true);
    CameraModel cm;
    if (model_name == "OPENCV") {
      cm = CameraModel::kOpenCV;
      k.k1 = Number(frame, t, "k1", where, false);
      k.k2 = Number(frame, t, "k2", where, false);
      k.p1 = Number(frame, t, "p1", where, false);
      k.p2 = Number(frame, t, "p2", where, false);
      k.k3 = Number(frame, t, "k3", where, false);
      if (k.k3 != 0) cm = CameraModel::kFullOpenCV;
    } else if (model_name == "PINHOLE") {
      cm = CameraModel::kPinhole;
    } else if (model_name == "SIMPLE_PINHOLE") {
      cm = CameraModel::kSimplePinhole;
    } else {
      ThrowError(where, ": camera_model '", model_name,
                 "' is not supported (OPENCV, PINHOLE, SIMPLE_PINHOLE).");
    }
    Camera camera;
    try {
      camera = Camera::Create(cm, static_cast<int>(w), static_cast<int>(h), k);
      camera.Check();
    } catch (const Error& e) {
      ThrowError(where, ": ", e.what());
    }
    std::vector<double> key = camera.params;
    key.insert(key.begin(), {static_cast<double>(cm), w, h});
    auto it = camera_ids.find(key);
    if (it == camera_ids.end()) {
      camera.camera_id = static_cast<int>(camera_ids.size()) + 1;
      it = camera_ids.emplace(key, camera.camera_id).first;
      model.cameras[camera.camera_id] = camera;
    }

    const auto& m = frame.value("transform_matrix", nlohmann::json());
    if (!m.is_array() || m.size() < 3) ThrowError(where, " lacks a 4x4 'transform_matrix'.");
    Eigen::Matrix4d c2w_gl = Eigen::Matrix4d::Identity();
    for (int r = 0; r < 3; ++r) {
      if (!m[r].is_array() || m[r].size() != 4) ThrowError(where, ": 'transform_matrix' is not 4x4.");
      for (int c = 0; c < 4; ++c) {
        if (!m[r][c].is_number() || !std::isfinite(m[r][c].get<double>())) {
          ThrowError(where, ": 'transform_matrix' holds a value that is not a finite number.");
        }
        c2w_gl(r, c) = m[r][c].get<double>();
      }
    }
    const Eigen::Matrix4d c2w = c2w_gl * kFlipYZ;
    const Eigen::Matrix3d r = c2w.topLeftCorner<3, 3>();
    if ((r * r.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-4 || r.determinant() < 0) {
      ThrowError(where, ": 'transform_matrix' has no rotation part (scaled or mirrored axes).");
    }
    Image image;
    image.image_id = image_id;
    image.camera_id = it->second;
    const std::string path = frame["file_path"].get<std::string>();
    image.name = std::filesystem::path(path).filename().string();
    Rigid3d world_from_cam(Eigen::Quaterniond(r).normalized(), c2w.topRightCorner<3, 1>());
    image.cam_from_world = world_from_cam.Inverse();
    model.images[image_id] = image;
    if (file_paths) file_paths->push_back(path);
  }
  return model;
}

}  // namespace

nlohmann::json ModelToTransforms(const SparseModel& model, const std::string& image_prefix) {
  const auto intrinsics = [](const Camera& c) {
    const Intrinsics k = c.GetIntrinsics();
    nlohmann::json j = {{"fl_x", k.fx}, {"fl_y", k.fy}, {"cx", k.cx}, {"cy", k.cy},
                        {"w", c.width}, {"h", c.height}};
    if (c.model == CameraModel::kPinhole || c.model == CameraModel::kSimplePinhole) {
      j["camera_model"] = "PINHOLE";
    } else {
      if (k.k4 != 0 || k.k5 != 0 || k.k6 != 0) {
        ThrowError("Camera ", c.camera_id, " has rational distortion (k4-k6), which ",
                   "transforms.json cannot hold.");
      }
      j["camera_model"] = "OPENCV";
      j["k1"] = k.k1, j["k2"] = k.k2, j["p1"] = k.p1, j["p2"] = k.p2;
      if (k.k3 != 0) j["k3"] = k.k3;
    }
    return j;
  };
  nlohmann::json out = nlohmann::json::object();
  const bool shared = model.cameras.size() == 1;
  if (shared) out = intrinsics(model.cameras.begin()->second);
  out["frames"] = nlohmann::json::array();
  for (const auto& entry : model.images) {
    const Image& image = entry.second;  // (a structured binding cannot be captured in C++17)
    const Eigen::Matrix4d c2w_gl = [&] {
      Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
      const Rigid3d world_from_cam = image.cam_from_world.Inverse();
      m.topLeftCorner<3, 3>() = world_from_cam.rotation.toRotationMatrix();
      m.topRightCorner<3, 1>() = world_from_cam.translation;
      return Eigen::Matrix4d(m * kFlipYZ);
    }();
    nlohmann::json frame = shared ? nlohmann::json::object() : intrinsics(model.CameraOf(image));
    frame["file_path"] = image_prefix + image.name;
    nlohmann::json rows = nlohmann::json::array();
    for (int r = 0; r < 4; ++r) rows.push_back({c2w_gl(r, 0), c2w_gl(r, 1), c2w_gl(r, 2), c2w_gl(r, 3)});
    frame["transform_matrix"] = rows;
    out["frames"].push_back(frame);
  }
  return out;
}

SparseModel ReadTransformsJson(const std::string& path, std::vector<std::string>* file_paths) {
  nlohmann::json t;
  try {
    t = nlohmann::json::parse(ReadFileToString(path));
  } catch (const nlohmann::json::exception&) {
    ThrowError("'", path, "' is not valid JSON.");
  }
  return TransformsToModel(t, path, file_paths);
}

void WriteTransformsJson(const SparseModel& model, const std::string& path,
                         const std::string& image_prefix) {
  WriteFileAtomic(path, ModelToTransforms(model, image_prefix).dump(2) + "\n");
}

}  // namespace facemvs
