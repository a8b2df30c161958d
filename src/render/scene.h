// Private: the scene both back-ends draw, prepared once from a mesh.
#pragma once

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

inline float Shade(const RenderOptions& options, const Eigen::Vector3f& normal,
                   const Eigen::Vector3f& light) {
  if (options.unlit) return 1.0f;
  return static_cast<float>(options.ambient +
                            options.diffuse * std::max(0.0f, normal.dot(light)));
}

}  // namespace facemvs::render_internal
