#include "facemvs/core/camera_json.h"

#include <algorithm>
#include <cmath>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {

nlohmann::json CameraToJson(const Camera& camera) {
  return {{"model", CameraModelName(camera.model)},
          {"width", camera.width},
          {"height", camera.height},
          {"params", camera.params},
          {"pixel_convention", "COLMAP: the centre of the top-left pixel is (0.5, 0.5)"}};
}

Camera CameraFromJson(const nlohmann::json& json, const std::string& source) {
  Camera camera;
  try {
    camera.model = CameraModelFromName(json.at("model").get<std::string>());
    camera.width = json.at("width").get<int>();
    camera.height = json.at("height").get<int>();
    camera.params = json.at("params").get<std::vector<double>>();
  } catch (const nlohmann::json::exception&) {
    ThrowError("Camera file '", source, "' lacks model, width, height or params; write it with ",
               "'facemvs calibrate'.");
  } catch (const Error& e) {
    ThrowError("Camera file '", source, "': ", e.what());
  }
  try {
    camera.Check();
  } catch (const Error& e) {
    ThrowError("Camera file '", source, "': ", e.what());
  }
  return camera;
}

Camera ReadCameraJson(const std::string& path) {
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(ReadFileToString(path));
  } catch (const nlohmann::json::exception&) {
    ThrowError("Camera file '", path, "' is not valid JSON.");
  }
  if (json.contains("camera")) json = json["camera"];
  return CameraFromJson(json, path);
}

Camera CropCamera(const Camera& camera, int x0, int y0, int width, int height) {
  if (width <= 0 || height <= 0 || x0 < 0 || y0 < 0 || x0 + width > camera.width ||
      y0 + height > camera.height) {
    ThrowError("Crop ", width, "x", height, "+", x0, "+", y0, " does not lie inside the ",
               camera.width, "x", camera.height, " image.");
  }
  Intrinsics k = camera.GetIntrinsics();
  k.cx -= x0;
  k.cy -= y0;
  Camera out = Camera::Create(camera.model, width, height, k);
  out.camera_id = camera.camera_id;
  return out;
}

Camera ResizeCamera(const Camera& camera, int width, int height) {
  if (width <= 0 || height <= 0) ThrowError("Cannot resize an image to ", width, "x", height, ".");
  const double sx = static_cast<double>(width) / camera.width;
  const double sy = static_cast<double>(height) / camera.height;
  Intrinsics k = camera.GetIntrinsics();
  k.fx *= sx, k.cx *= sx;
  k.fy *= sy, k.cy *= sy;
  CameraModel model = camera.model;
  const bool single_focal = model == CameraModel::kSimplePinhole ||
                            model == CameraModel::kSimpleRadial || model == CameraModel::kRadial;
  if (single_focal && std::abs(sx - sy) > 1e-12) {
    // An anisotropic resize needs two focal lengths.
    model = camera.HasDistortion() ? CameraModel::kOpenCV : CameraModel::kPinhole;
  }
  Camera out = Camera::Create(model, width, height, k);
  out.camera_id = camera.camera_id;
  return out;
}

Camera ShrinkCamera(const Camera& camera, int max_size) {
  const int long_side = std::max(camera.width, camera.height);
  if (max_size <= 0 || long_side <= max_size) return camera;
  const double s = static_cast<double>(max_size) / long_side;
  return ResizeCamera(camera, static_cast<int>(std::lround(camera.width * s)),
                      static_cast<int>(std::lround(camera.height * s)));
}

}  // namespace facemvs
