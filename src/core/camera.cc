#include "facemvs/core/camera.h"

#include <Eigen/Dense>
#include <cmath>

#include "facemvs/core/error.h"

namespace facemvs {

std::string CameraModelName(CameraModel model) {
  switch (model) {
    case CameraModel::kSimplePinhole: return "SIMPLE_PINHOLE";
    case CameraModel::kPinhole: return "PINHOLE";
    case CameraModel::kSimpleRadial: return "SIMPLE_RADIAL";
    case CameraModel::kRadial: return "RADIAL";
    case CameraModel::kOpenCV: return "OPENCV";
    case CameraModel::kFullOpenCV: return "FULL_OPENCV";
  }
  return "UNKNOWN";
}

CameraModel CameraModelFromName(const std::string& name) {
  for (CameraModel m : {CameraModel::kSimplePinhole, CameraModel::kPinhole,
                        CameraModel::kSimpleRadial, CameraModel::kRadial, CameraModel::kOpenCV,
                        CameraModel::kFullOpenCV}) {
    if (CameraModelName(m) == name) return m;
  }
  ThrowError("Camera model '", name,
             "' is not supported; use SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV or "
             "FULL_OPENCV.");
}

int CameraModelNumParams(CameraModel model) {
  switch (model) {
    case CameraModel::kSimplePinhole: return 3;
    case CameraModel::kPinhole: return 4;
    case CameraModel::kSimpleRadial: return 4;
    case CameraModel::kRadial: return 5;
    case CameraModel::kOpenCV: return 8;
    case CameraModel::kFullOpenCV: return 12;
  }
  return 0;
}

void ScaleFocalLength(double scale, Camera* camera) {
  Intrinsics k = camera->GetIntrinsics();
  k.fx *= scale;
  k.fy *= scale;
  const int id = camera->camera_id;
  *camera = Camera::Create(camera->model, camera->width, camera->height, k);
  camera->camera_id = id;
}

Camera Camera::Create(CameraModel model, int width, int height, const Intrinsics& k) {
  Camera camera;
  camera.model = model;
  camera.width = width;
  camera.height = height;
  const bool single_focal = model == CameraModel::kSimplePinhole ||
                            model == CameraModel::kSimpleRadial || model == CameraModel::kRadial;
  if (single_focal && k.fx != k.fy) {
    ThrowError("Camera model ", CameraModelName(model), " has one focal length but fx = ", k.fx,
               " and fy = ", k.fy, "; use PINHOLE or OPENCV.");
  }
  switch (model) {
    case CameraModel::kSimplePinhole: camera.params = {k.fx, k.cx, k.cy}; break;
    case CameraModel::kPinhole: camera.params = {k.fx, k.fy, k.cx, k.cy}; break;
    case CameraModel::kSimpleRadial: camera.params = {k.fx, k.cx, k.cy, k.k1}; break;
    case CameraModel::kRadial: camera.params = {k.fx, k.cx, k.cy, k.k1, k.k2}; break;
    case CameraModel::kOpenCV:
      camera.params = {k.fx, k.fy, k.cx, k.cy, k.k1, k.k2, k.p1, k.p2};
      break;
    case CameraModel::kFullOpenCV:
      camera.params = {k.fx, k.fy, k.cx, k.cy, k.k1, k.k2, k.p1, k.p2, k.k3, k.k4, k.k5, k.k6};
      break;
  }
  const Intrinsics back = camera.GetIntrinsics();
  const bool lost = back.k1 != k.k1 || back.k2 != k.k2 || back.p1 != k.p1 || back.p2 != k.p2 ||
                    back.k3 != k.k3 || back.k4 != k.k4 || back.k5 != k.k5 || back.k6 != k.k6;
  if (lost) {
    ThrowError("Camera model ", CameraModelName(model),
               " cannot hold the given distortion coefficients; use OPENCV or FULL_OPENCV.");
  }
  return camera;
}

Eigen::Matrix3d Camera::CalibrationMatrix() const {
  const Intrinsics k = GetIntrinsics();
  Eigen::Matrix3d m;
  m << k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1;
  return m;
}

Intrinsics Camera::GetIntrinsics() const {
  FACEMVS_CHECK(static_cast<int>(params.size()) == CameraModelNumParams(model));
  Intrinsics k;
  const auto& p = params;
  switch (model) {
    case CameraModel::kSimplePinhole:
      k.fx = k.fy = p[0], k.cx = p[1], k.cy = p[2];
      break;
    case CameraModel::kPinhole:
      k.fx = p[0], k.fy = p[1], k.cx = p[2], k.cy = p[3];
      break;
    case CameraModel::kSimpleRadial:
      k.fx = k.fy = p[0], k.cx = p[1], k.cy = p[2], k.k1 = p[3];
      break;
    case CameraModel::kRadial:
      k.fx = k.fy = p[0], k.cx = p[1], k.cy = p[2], k.k1 = p[3], k.k2 = p[4];
      break;
    case CameraModel::kOpenCV:
      k.fx = p[0], k.fy = p[1], k.cx = p[2], k.cy = p[3];
      k.k1 = p[4], k.k2 = p[5], k.p1 = p[6], k.p2 = p[7];
      break;
    case CameraModel::kFullOpenCV:
      k.fx = p[0], k.fy = p[1], k.cx = p[2], k.cy = p[3];
      k.k1 = p[4], k.k2 = p[5], k.p1 = p[6], k.p2 = p[7];
      k.k3 = p[8], k.k4 = p[9], k.k5 = p[10], k.k6 = p[11];
      break;
  }
  return k;
}

bool Camera::HasDistortion() const {
  const Intrinsics k = GetIntrinsics();
  return k.k1 != 0 || k.k2 != 0 || k.p1 != 0 || k.p2 != 0 || k.k3 != 0 || k.k4 != 0 ||
         k.k5 != 0 || k.k6 != 0;
}

void Camera::Check() const {
  if (width <= 0 || height <= 0) {
    ThrowError("Camera ", camera_id, " has size ", width, "x", height,
               "; width and height must be positive.");
  }
  if (static_cast<int>(params.size()) != CameraModelNumParams(model)) {
    ThrowError("Camera ", camera_id, " of model ", CameraModelName(model), " needs ",
               CameraModelNumParams(model), " parameters but has ", params.size(), ".");
  }
  for (double v : params) {
    if (!std::isfinite(v)) ThrowError("Camera ", camera_id, " has a parameter that is not finite.");
  }
  const Intrinsics k = GetIntrinsics();
  if (k.fx <= 0 || k.fy <= 0) {
    ThrowError("Camera ", camera_id, " has a non-positive focal length (", k.fx, ", ", k.fy, ").");
  }
}

Eigen::Vector2d Distort(const Intrinsics& k, const Eigen::Vector2d& u) {
  const double x = u.x(), y = u.y();
  const double r2 = x * x + y * y;
  const double r4 = r2 * r2, r6 = r4 * r2;
  const double radial =
      (1 + k.k1 * r2 + k.k2 * r4 + k.k3 * r6) / (1 + k.k4 * r2 + k.k5 * r4 + k.k6 * r6);
  return {x * radial + 2 * k.p1 * x * y + k.p2 * (r2 + 2 * x * x),
          y * radial + k.p1 * (r2 + 2 * y * y) + 2 * k.p2 * x * y};
}

Eigen::Vector2d Undistort(const Intrinsics& k, const Eigen::Vector2d& d) {
  // Newton's method with a numerical Jacobian, starting at the distorted point.
  Eigen::Vector2d u = d;
  for (int iter = 0; iter < 100; ++iter) {
    const Eigen::Vector2d residual = Distort(k, u) - d;
    if (residual.squaredNorm() < 1e-30) break;
    Eigen::Matrix2d jacobian;
    const double step = 1e-7 * std::max(1.0, u.norm());
    for (int c = 0; c < 2; ++c) {
      Eigen::Vector2d up = u, um = u;
      up[c] += step;
      um[c] -= step;
      jacobian.col(c) = (Distort(k, up) - Distort(k, um)) / (2 * step);
    }
    const Eigen::Vector2d delta = jacobian.partialPivLu().solve(residual);
    u -= delta;
    if (delta.squaredNorm() < 1e-32) break;
  }
  return u;
}

Eigen::Vector2d Camera::ImgFromCam(const Eigen::Vector2d& normalized) const {
  const Intrinsics k = GetIntrinsics();
  const Eigen::Vector2d d = HasDistortion() ? Distort(k, normalized) : normalized;
  return {k.fx * d.x() + k.cx, k.fy * d.y() + k.cy};
}

Eigen::Vector2d Camera::CamFromImg(const Eigen::Vector2d& pixel) const {
  const Intrinsics k = GetIntrinsics();
  const Eigen::Vector2d d((pixel.x() - k.cx) / k.fx, (pixel.y() - k.cy) / k.fy);
  return HasDistortion() ? Undistort(k, d) : d;
}

Camera Camera::Undistorted() const {
  Intrinsics k = GetIntrinsics();
  Intrinsics pin;
  pin.fx = k.fx, pin.fy = k.fy, pin.cx = k.cx, pin.cy = k.cy;
  Camera out = Create(CameraModel::kPinhole, width, height, pin);
  out.camera_id = camera_id;
  return out;
}

}  // namespace facemvs
