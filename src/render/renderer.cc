#include "facemvs/render/renderer.h"

#include <algorithm>
#include <cmath>

#include "facemvs/core/error.h"
#include "facemvs/core/image_io.h"
#include "scene.h"

namespace facemvs {

std::unique_ptr<Renderer> CreateEmbreeRenderer(const TriangleMesh& mesh,
                                               const RenderOptions& options);
std::unique_ptr<Renderer> CreateOSMesaRenderer(const TriangleMesh& mesh,
                                               const RenderOptions& options);

void RenderOptions::Check() const {
  if (ambient < 0 || diffuse < 0) ThrowError("Lighting terms must not be negative.");
  if (!(light_direction_in_world.norm() > 0)) ThrowError("The light direction must be non-zero.");
  if (distortion_supersample < 1 || distortion_supersample > 4) {
    ThrowError("distortion_supersample must be 1 to 4.");
  }
}

RendererType RendererTypeFromName(const std::string& name) {
  if (name == "embree") return RendererType::kEmbree;
  if (name == "osmesa") return RendererType::kOSMesa;
  ThrowError("Unknown renderer '", name, "'; use embree or osmesa.");
}

std::string RendererTypeName(RendererType type) {
  return type == RendererType::kEmbree ? "embree" : "osmesa";
}

std::unique_ptr<Renderer> CreateRenderer(RendererType type, const TriangleMesh& mesh,
                                         const RenderOptions& options) {
  options.Check();
  if (mesh.faces.empty()) ThrowError("Cannot render a point cloud: the mesh has no faces.");
  mesh.Check();
  if (type == RendererType::kEmbree) return CreateEmbreeRenderer(mesh, options);
  return CreateOSMesaRenderer(mesh, options);
}

namespace render_internal {

Scene PrepareScene(const TriangleMesh& mesh, const RenderOptions& options) {
  Scene scene;
  scene.mesh = mesh;
  if (!scene.mesh.HasNormals()) scene.mesh.ComputeVertexNormals();
  if (mesh.HasTexture()) scene.texture_float = ToFloat(mesh.texture);
  scene.light_in_world = options.light_direction_in_world.normalized().cast<float>();
  return scene;
}

Eigen::Vector3f SampleTexture(const cv::Mat& texture, float u, float v) {
  const int w = texture.cols, h = texture.rows;
  const float x = u * w - 0.5f;
  const float y = (1.0f - v) * h - 0.5f;
  const float fx = std::floor(x), fy = std::floor(y);
  const float ax = x - fx, ay = y - fy;
  const auto clampi = [](int i, int n) { return std::min(std::max(i, 0), n - 1); };
  const int x0 = clampi(static_cast<int>(fx), w), x1 = clampi(static_cast<int>(fx) + 1, w);
  const int y0 = clampi(static_cast<int>(fy), h), y1 = clampi(static_cast<int>(fy) + 1, h);
  const auto at = [&](int yy, int xx) {
    const cv::Vec3f& c = texture.at<cv::Vec3f>(yy, xx);
    return Eigen::Vector3f(c[0], c[1], c[2]);
  };
  return (1 - ay) * ((1 - ax) * at(y0, x0) + ax * at(y0, x1)) +
         ay * ((1 - ax) * at(y1, x0) + ax * at(y1, x1));
}

}  // namespace render_internal
}  // namespace facemvs
