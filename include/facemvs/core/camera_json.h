// camera.json: a calibrated camera (COLMAP model name and parameters) with its provenance.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "facemvs/core/camera.h"

namespace facemvs {

nlohmann::json CameraToJson(const Camera& camera);
// Throws naming `source` when fields are missing or invalid.
Camera CameraFromJson(const nlohmann::json& json, const std::string& source);
Camera ReadCameraJson(const std::string& path);

// Adjusts intrinsics for image crops and resizes (COLMAP's convention: pixel (i, j) covers
// [i, i+1) x [j, j+1), so continuous coordinates scale and shift directly). The principal
// point is moved by the crop offset, never to the crop's centre.
Camera CropCamera(const Camera& camera, int x0, int y0, int width, int height);
Camera ResizeCamera(const Camera& camera, int width, int height);
// The camera of its photo shrunk so that the longer side is at most max_size (sizes rounded
// to the nearest pixel); unchanged when it is already, or when max_size <= 0.
Camera ShrinkCamera(const Camera& camera, int max_size);

}  // namespace facemvs
