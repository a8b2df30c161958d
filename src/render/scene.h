// Private: the scene both back-ends draw, prepared once from a mesh.
#pragma once

#include <vector>

#include "facemvs/core/camera.h"
#include "facemvs/core/mesh.h"
#include "facemvs/render/renderer.h"

namespace facemvs::render_internal {

// A copy of the mesh with vertex normals, and the texture as float BGR for lookups.
struct Scene {
  TriangleMesh mesh;
  cv::Mat texture_float;  // CV_32FC3 BGR, empty without texture
  Eigen::Vector3f light_in_world;
};

Scene PrepareScene(const TriangleMesh& mesh, const RenderOptions& options);

// Bilinear lookup with clamp-to-edge; (u, v) in OBJ convention (v = 0 bottom), texel centres
// at ((i + 0.5) / W, 1 - (j + 0.5) / H): the same as OpenGL's GL_LINEAR.
Eigen::Vector3f SampleTexture(const cv::Mat& texture, float u, float v);

// Undistorted normalized coordinates of every pixel centre of a camera, kept for the last
// camera seen: undistortion is iterative and cameras repeat across views.
class PixelRayCache {
 public:
  const std::vector<Eigen::Vector2d>& Get(const Camera& camera) {
    if (camera.model != model_ || camera.width != width_ || camera.height != height_ ||
        camera.params != params_) {
      model_ = camera.model, width_ = camera.width, height_ = camera.height;
      params_ = camera.params;
      rays_.resize(static_cast<size_t>(width_) * height_);
#pragma omp parallel for schedule(static)
      for (int y = 0; y < height_; ++y) {
        for (int x = 0; x < width_; ++x) {
          rays_[static_cast<size_t>(y) * width_ + x] = camera.CamFromImg({x + 0.5, y + 0.5});
        }
      }
    }
    return rays_;
  }

 private:
  CameraModel model_ = CameraModel::kPinhole;
  int width_ = 0, height_ = 0;
  std::vector<double> params_;
  std::vector<Eigen::Vector2d> rays_;
};

inline float Shade(const RenderOptions& options, const Eigen::Vector3f& normal,
                   const Eigen::Vector3f& light) {
  if (options.unlit) return 1.0f;
  return static_cast<float>(options.ambient +
                            options.diffuse * std::max(0.0f, normal.dot(light)));
}

}  // namespace facemvs::render_internal
