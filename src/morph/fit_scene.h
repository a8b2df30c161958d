// Private to the morph module's tests and benchmarks: a synthetic fitting problem with a
// known answer.
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "facemvs/morph/fit.h"

namespace facemvs::internal {

// A face of the model with a random identity and expression, seen as a noisy oriented point
// cloud in some world frame, with 20 % of its face region cut out.
struct Scene {
  Eigen::VectorXf true_shape;  // model frame
  Eigen::VectorXd alpha, beta;
  Sim3d world_from_model;
  FitInput input;
  std::vector<bool> removed_vertex;
};

// detail_mm: a ripple along the normals (25 mm wavelength) that the linear model cannot
// express, for the non-rigid refinement to recover.
inline Scene MakeScene(const MorphableModel& m, double world_scale, uint32_t seed,
                       double detail_mm = 0, double spacing = 0.0006) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g;
  Scene s;
  Eigen::VectorXf alpha(m.NumIdentityModes()), beta(m.NumExpressionModes());
  for (int i = 0; i < alpha.size(); ++i) alpha[i] = g(rng);
  for (int i = 0; i < beta.size(); ++i) beta[i] = 0.5f * g(rng);
  s.true_shape = m.Shape(alpha, beta);
  s.alpha = alpha.cast<double>();
  s.beta = beta.cast<double>();
  if (detail_mm > 0) {
    TriangleMesh smooth = m.ToMesh(s.true_shape);
    smooth.ComputeVertexNormals();
    const double k = 2 * M_PI / 0.025;
    for (int v = 0; v < m.NumVertices(); ++v) {
      const Eigen::Vector3f p = smooth.vertices[v];
      const float h = static_cast<float>(0.001 * detail_mm * std::sin(k * p.x()) * std::sin(k * p.y()));
      s.true_shape.segment<3>(3 * v) += h * smooth.normals[v];
    }
  }
  s.world_from_model.scale = world_scale;
  s.world_from_model.rotation = Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.2, 1, 0.1).normalized());
  s.world_from_model.translation = Eigen::Vector3d(0.3, -0.1, 1.2) * world_scale;
  const TriangleMesh mesh = m.ToMesh(s.true_shape);
  const std::string region = m.regions.count("face_narrow") ? "face_narrow" : "face";
  // The hole: region vertices nearest to a point on the left cheek, 20 % of them.
  std::vector<int> region_vertices;
  for (int v = 0; v < m.NumVertices(); ++v) {
    if (m.InRegion(region, v)) region_vertices.push_back(v);
  }
  const Eigen::Vector3f cheek = 0.5f * (s.true_shape.segment<3>(3 * m.landmarks_ibug68[2]) +
                                        s.true_shape.segment<3>(3 * m.landmarks_ibug68[31]));
  std::vector<std::pair<float, int>> by_distance;
  for (int v : region_vertices) {
    by_distance.emplace_back((s.true_shape.segment<3>(3 * v) - cheek).norm(), v);
  }
  std::sort(by_distance.begin(), by_distance.end());
  const float hole_radius = by_distance[by_distance.size() / 5].first;
  s.removed_vertex.assign(m.NumVertices(), false);
  for (size_t i = 0; i < by_distance.size() / 5; ++i) s.removed_vertex[by_distance[i].second] = true;
  // Points: uniform on the region's triangles, 0.2 mm noise, outside the hole.
  std::uniform_real_distribution<float> u(0, 1);
  for (const auto& t : m.faces) {
    if (!m.InRegion(region, t[0]) || !m.InRegion(region, t[1]) || !m.InRegion(region, t[2])) continue;
    const Eigen::Vector3f a = mesh.vertices[t[0]], b = mesh.vertices[t[1]], c = mesh.vertices[t[2]];
    const Eigen::Vector3f n = (b - a).cross(c - a);
    const float expected = 0.5f * n.norm() / static_cast<float>(spacing * spacing);
    const int count = static_cast<int>(expected) + (u(rng) < expected - int(expected) ? 1 : 0);
    for (int k = 0; k < count; ++k) {
      float r1 = u(rng), r2 = u(rng);
      if (r1 + r2 > 1) r1 = 1 - r1, r2 = 1 - r2;
      Eigen::Vector3f p = a + r1 * (b - a) + r2 * (c - a);
      if ((p - cheek).norm() < hole_radius) continue;
      p += 0.0002f * Eigen::Vector3f(g(rng), g(rng), g(rng));
      s.input.points.vertices.push_back((s.world_from_model * p.cast<double>()).cast<float>());
      s.input.points.normals.push_back(
          (s.world_from_model.rotation * n.normalized().cast<double>()).cast<float>());
    }
  }
  for (int id = 0; id < 68; ++id) {
    Landmark3D l;
    l.id = id;
    const Eigen::Vector3f p = s.true_shape.segment<3>(3 * m.landmarks_ibug68[id]) +
                              0.001f * Eigen::Vector3f(g(rng), g(rng), g(rng));
    l.point = s.world_from_model * p.cast<double>();
    s.input.landmarks.push_back(l);
  }
  return s;
}

}  // namespace facemvs::internal
