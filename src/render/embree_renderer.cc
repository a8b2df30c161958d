// Ray casting through the full camera model (distortion included): one ray per pixel centre.
#include <memory>

#include "facemvs/render/ray_caster.h"
#include "facemvs/render/renderer.h"
#include "scene.h"

namespace facemvs {
namespace {

using render_internal::Scene;

class EmbreeRenderer : public Renderer {
 public:
  EmbreeRenderer(const TriangleMesh& mesh, const RenderOptions& options)
      : options_(options),
        scene_(render_internal::PrepareScene(mesh, options)),
        caster_(scene_.mesh) {}

  RenderResult Render(const Camera& camera, const Rigid3d& cam_from_world) override {
    camera.Check();
    RenderResult out;
    out.color = cv::Mat(camera.height, camera.width, CV_32FC3, cv::Scalar::all(0));
    out.depth = cv::Mat(camera.height, camera.width, CV_32F, cv::Scalar(0));
    out.mask = cv::Mat(camera.height, camera.width, CV_8U, cv::Scalar(0));
    out.face_id = cv::Mat(camera.height, camera.width, CV_32S, cv::Scalar(-1));
    if (options_.surface_buffers) {
      out.albedo = cv::Mat(camera.height, camera.width, CV_32FC3, cv::Scalar::all(0));
      out.normal = cv::Mat(camera.height, camera.width, CV_32FC3, cv::Scalar::all(0));
    }
    const Eigen::Matrix3d world_from_cam_r = cam_from_world.rotation.inverse().toRotationMatrix();
    const Eigen::Vector3f origin = cam_from_world.Inverse().translation.cast<float>();
    const TriangleMesh& mesh = scene_.mesh;
    const std::vector<Eigen::Vector2d>& rays = ray_cache_.Get(camera);
#pragma omp parallel for schedule(dynamic, 4)
    for (int y = 0; y < camera.height; ++y) {
      for (int x = 0; x < camera.width; ++x) {
        const Eigen::Vector2d& n = rays[static_cast<size_t>(y) * camera.width + x];
        // Direction with z = 1 in the camera: the hit distance is then the depth.
        const Eigen::Vector3f dir =
            (world_from_cam_r * Eigen::Vector3d(n.x(), n.y(), 1.0)).cast<float>();
        const RayHit hit = caster_.Intersect(origin, dir);
        if (!hit.hit) continue;
        const auto& f = mesh.faces[hit.face];
        const float w0 = 1 - hit.u - hit.v, w1 = hit.u, w2 = hit.v;
        Eigen::Vector3f normal =
            (w0 * mesh.normals[f[0]] + w1 * mesh.normals[f[1]] + w2 * mesh.normals[f[2]])
                .normalized();
        if (normal.dot(dir) > 0) normal = -normal;
        Eigen::Vector3f albedo = options_.default_albedo;
        if (mesh.HasTexture()) {
          const auto& ft = mesh.face_texcoords[hit.face];
          const Eigen::Vector2f uv = w0 * mesh.texcoords[ft[0]] + w1 * mesh.texcoords[ft[1]] +
                                     w2 * mesh.texcoords[ft[2]];
          albedo = render_internal::SampleTexture(scene_.texture_float, uv.x(), uv.y());
        } else if (mesh.HasColors()) {
          // Vertex colours are RGB; the image is BGR.
          const Eigen::Vector3f rgb =
              w0 * mesh.colors[f[0]] + w1 * mesh.colors[f[1]] + w2 * mesh.colors[f[2]];
          albedo = Eigen::Vector3f(rgb.z(), rgb.y(), rgb.x());
        }
        const float shade = render_internal::Shade(options_, normal, scene_.light_in_world);
        out.color.at<cv::Vec3f>(y, x) =
            cv::Vec3f(albedo.x() * shade, albedo.y() * shade, albedo.z() * shade);
        out.depth.at<float>(y, x) = hit.t;
        out.mask.at<uint8_t>(y, x) = 255;
        out.face_id.at<int>(y, x) = hit.face;
        if (options_.surface_buffers) {
          out.albedo.at<cv::Vec3f>(y, x) = cv::Vec3f(albedo.x(), albedo.y(), albedo.z());
          out.normal.at<cv::Vec3f>(y, x) = cv::Vec3f(normal.x(), normal.y(), normal.z());
        }
      }
    }
    return out;
  }

 private:
  RenderOptions options_;
  Scene scene_;
  RayCaster caster_;
  render_internal::PixelRayCache ray_cache_;
};

}  // namespace

std::unique_ptr<Renderer> CreateEmbreeRenderer(const TriangleMesh& mesh,
                                               const RenderOptions& options) {
  return std::make_unique<EmbreeRenderer>(mesh, options);
}

}  // namespace facemvs
