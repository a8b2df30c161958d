// nerfstudio's transforms.json: intrinsics (fl_x, fl_y, cx, cy, w, h, k1, k2, p1, p2 and
// camera_model OPENCV / PINHOLE / SIMPLE_PINHOLE, globally or per frame) and per-frame
// transform_matrix, camera-to-world in OpenGL axes (x right, y up, z backwards).
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "facemvs/core/sparse_model.h"

namespace facemvs {

struct TransformsFrame {
  std::string file_path;  // as written in the file (relative to its folder)
};

// Frames become images in file order (image ids 1..N), named by the file name of file_path.
// Throws naming the frame and key that are missing or not finite.
SparseModel TransformsToModel(const nlohmann::json& transforms, const std::string& source,
                              std::vector<std::string>* file_paths = nullptr);
// Images in id order; file_path = image_prefix + name.
nlohmann::json ModelToTransforms(const SparseModel& model, const std::string& image_prefix = "images/");

SparseModel ReadTransformsJson(const std::string& path, std::vector<std::string>* file_paths = nullptr);
void WriteTransformsJson(const SparseModel& model, const std::string& path,
                         const std::string& image_prefix = "images/");

}  // namespace facemvs
