// Pinhole camera with the COLMAP camera models and OpenCV's radial-tangential (and rational)
// distortion. Pixel convention as in COLMAP: the centre of the top-left pixel is (0.5, 0.5).
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

namespace facemvs {

enum class CameraModel {
  kSimplePinhole,  // f, cx, cy
  kPinhole,        // fx, fy, cx, cy
  kSimpleRadial,   // f, cx, cy, k
  kRadial,         // f, cx, cy, k1, k2
  kOpenCV,         // fx, fy, cx, cy, k1, k2, p1, p2
  kFullOpenCV,     // fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6
};

// COLMAP's name of a model ("PINHOLE", ...); throws for names we do not support.
std::string CameraModelName(CameraModel model);
CameraModel CameraModelFromName(const std::string& name);
int CameraModelNumParams(CameraModel model);

// The model-independent form of the intrinsics; unused coefficients are zero.
struct Intrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0, k4 = 0, k5 = 0, k6 = 0;
};

struct Camera {
  int camera_id = 1;
  CameraModel model = CameraModel::kPinhole;
  int width = 0;
  int height = 0;
  std::vector<double> params;  // in COLMAP's order for `model`

  // Builds a camera of `model` from generic intrinsics; throws if the model cannot represent
  // them (for example fx != fy in SIMPLE_PINHOLE).
  static Camera Create(CameraModel model, int width, int height, const Intrinsics& intrinsics);

  Intrinsics GetIntrinsics() const;
  // K = [fx 0 cx; 0 fy cy; 0 0 1] (COLMAP convention: pixel centres at +0.5); distortion,
  // if any, is not in it.
  Eigen::Matrix3d CalibrationMatrix() const;
  bool HasDistortion() const;
  // Throws facemvs::Error when sizes or parameters are invalid.
  void Check() const;

  // Normalized image coordinates (x/z, y/z) to pixels, applying distortion.
  Eigen::Vector2d ImgFromCam(const Eigen::Vector2d& normalized) const;
  // Pixels to undistorted normalized coordinates (Newton iteration on the distortion).
  Eigen::Vector2d CamFromImg(const Eigen::Vector2d& pixel) const;
  Eigen::Vector2d Project(const Eigen::Vector3d& point_in_cam) const {
    return ImgFromCam(point_in_cam.hnormalized());
  }
  // The same camera without distortion.
  Camera Undistorted() const;
};

// Multiplies fx and fy by `scale`; the principal point and distortion stay.
void ScaleFocalLength(double scale, Camera* camera);

// Applies / removes OpenCV distortion on normalized coordinates.
Eigen::Vector2d Distort(const Intrinsics& intrinsics, const Eigen::Vector2d& undistorted);
Eigen::Vector2d Undistort(const Intrinsics& intrinsics, const Eigen::Vector2d& distorted);

}  // namespace facemvs
