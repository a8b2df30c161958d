// Chessboard calibration with OpenCV (Zhang, "A Flexible New Technique for Camera
// Calibration", PAMI 2000): corners found in every photo, one camera solved, images whose
// reprojection error is far above the median dropped and the camera solved again.
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "facemvs/core/camera.h"

namespace facemvs {

enum class CalibrationModel {
  kPinhole,  // no distortion -> PINHOLE
  kRadial,   // k1, k2 -> RADIAL (or OPENCV with p = 0 when fx != fy)
  kOpenCV,   // k1, k2, p1, p2, k3 -> FULL_OPENCV
};
CalibrationModel CalibrationModelFromName(const std::string& name);

struct CalibrationOptions {
  std::string images_dir;
  int board_columns = 9;  // inner corners along a row
  int board_rows = 6;     // inner corners along a column
  double square_m = 0.024;
  // radial by default: k3 of the full model is poorly constrained unless boards fill the
  // image corners.
  CalibrationModel model = CalibrationModel::kRadial;
  bool fix_aspect = false;  // fx = fy
  // An image whose RMS error exceeds max(outlier_factor * median, outlier_floor_px) is
  // dropped and the camera solved again.
  double outlier_factor = 3.0;
  double outlier_floor_px = 0.5;
  void Check() const;
};

struct CalibrationResult {
  Camera camera;  // COLMAP convention (pixel centres at +0.5)
  double rms_px = 0;
  std::vector<std::string> used, not_found, rejected;
  std::map<std::string, double> image_rms_px;  // every image with a board, before rejection
  nlohmann::json ToJson(const CalibrationOptions& options) const;
};

// Parses "9x6".
void ParseBoardSize(const std::string& text, int* columns, int* rows);

CalibrationResult RunCalibration(const CalibrationOptions& options);

}  // namespace facemvs
