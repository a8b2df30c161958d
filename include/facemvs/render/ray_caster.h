// Embree ray casting against a triangle mesh: first hits and occlusion tests, used by the
// Embree renderer and by visibility checks (evaluation region, texture view selection).
#pragma once

#include <Eigen/Core>
#include <memory>

#include "facemvs/core/mesh.h"

namespace facemvs {

struct RayHit {
  bool hit = false;
  float t = 0;        // distance along the (not necessarily unit) direction
  int face = -1;
  float u = 0, v = 0;  // barycentric: p = (1-u-v) p0 + u p1 + v p2
};

class RayCaster {
 public:
  explicit RayCaster(const TriangleMesh& mesh);
  ~RayCaster();
  RayCaster(const RayCaster&) = delete;
  RayCaster& operator=(const RayCaster&) = delete;

  RayHit Intersect(const Eigen::Vector3f& origin, const Eigen::Vector3f& direction,
                   float t_near = 0, float t_far = 1e30f) const;
  // True when something lies on the segment origin + t * direction, t in (t_near, t_far).
  bool Occluded(const Eigen::Vector3f& origin, const Eigen::Vector3f& direction, float t_near,
                float t_far) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace facemvs
