// Off-screen rendering of a textured or vertex-coloured mesh into a camera, on the CPU:
// Embree ray casting or OSMesa rasterization of the same scene.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <opencv2/core/mat.hpp>
#include <string>

#include "facemvs/core/camera.h"
#include "facemvs/core/mesh.h"
#include "facemvs/core/rigid.h"

namespace facemvs {

struct RenderOptions {
  // Lighting: albedo * (ambient + diffuse * max(0, n . l)); both sides of a surface are lit.
  double ambient = 0.45;
  double diffuse = 0.55;
  // Direction towards the light, in world coordinates (normalized internally): above and
  // to the left of a face that looks towards +Z.
  Eigen::Vector3d light_direction_in_world = Eigen::Vector3d(0.4, 0.6, 1.0);
  // Albedo only (what a texture-baked reconstruction is compared with).
  bool unlit = false;
  // Albedo of a mesh with neither texture nor vertex colours.
  Eigen::Vector3f default_albedo = Eigen::Vector3f(0.7f, 0.7f, 0.7f);
  // OSMesa renders distorted cameras undistorted at this factor, then resamples.
  int distortion_supersample = 2;
  // Embree: also return the albedo and the world normal of every pixel (for shading
  // elsewhere, as synth's photo model does).
  bool surface_buffers = false;

  void Check() const;
};

struct RenderResult {
  cv::Mat color;  // CV_32FC3, BGR in [0, 1]; 0 where nothing is hit
  cv::Mat depth;  // CV_32F, z along the optical axis in metres; 0 where nothing is hit
  cv::Mat mask;   // CV_8U, 255 where the mesh covers the pixel centre
  cv::Mat face_id;  // CV_32S, the face hit per pixel, -1 elsewhere (Embree only; else empty)
  // With RenderOptions::surface_buffers (Embree only): CV_32FC3 BGR albedo, and the unit
  // surface normal in world coordinates facing the camera (x, y, z); 0 where nothing is hit.
  cv::Mat albedo, normal;
};

enum class RendererType { kEmbree, kOSMesa };
RendererType RendererTypeFromName(const std::string& name);
std::string RendererTypeName(RendererType type);

class Renderer {
 public:
  virtual ~Renderer() = default;
  virtual RenderResult Render(const Camera& camera, const Rigid3d& cam_from_world) = 0;
};

// The mesh is copied into the back-end's scene; normals are computed when missing.
std::unique_ptr<Renderer> CreateRenderer(RendererType type, const TriangleMesh& mesh,
                                         const RenderOptions& options = RenderOptions());

}  // namespace facemvs
