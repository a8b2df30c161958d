#include "facemvs/face/camera_check.h"

#include <algorithm>
#include <cmath>
#include <set>

#include "facemvs/core/error.h"
#include "facemvs/core/logging.h"

namespace facemvs {

void LandmarkCameraCheckOptions::Check() const {
  if (!(max_turn_deg > 0)) ThrowError("The camera check needs a positive turn.");
  if (!(max_yaw_deg > 0 && max_yaw_deg <= 90)) ThrowError("The check's yaw must be 0 to 90.");
  triangulation.Check();
}

namespace {

// Each view's median distance from its landmarks to their triangulation from the `trusted`
// views other than it (landmarks = 0 when it cannot be judged).
std::map<int, LandmarkCameraCheck> LeaveOneOut(const SparseModel& model,
                                               const std::map<int, Landmarks2D>& per_image,
                                               const std::set<int>& trusted,
                                               const LandmarkCameraCheckOptions& o) {
  std::map<int, LandmarkCameraCheck> out;
  // Which views see the face: judged from every trusted view (RANSAC keeps a moved one out
  // of the face's direction even where it spoils a leave-one-out triangulation).
  std::map<int, Landmarks2D> all;
  for (int id : trusted) all[id] = per_image.at(id);
  std::map<int, Eigen::Vector3d> all_points;
  for (const Landmark3D& l : TriangulateLandmarks(model, all, o.triangulation)) {
    all_points[l.id] = l.point;
  }
  Eigen::Vector3d center, forward;
  const bool framed = FaceFrame(all_points, &center, &forward);
  for (const auto& [image_id, points] : per_image) {
    const Image& image = model.images.at(image_id);
    const Camera& camera = model.CameraOf(image);
    LandmarkCameraCheck c;
    c.name = image.name;
    std::map<int, Landmarks2D> others;
    for (int id : trusted) {
      if (id != image_id) others[id] = per_image.at(id);
    }
    if (others.size() >= 2) {
      std::map<int, Eigen::Vector3d> by_id;
      for (const Landmark3D& l : TriangulateLandmarks(model, others, o.triangulation)) {
        by_id[l.id] = l.point;
      }
      const bool facing = framed && (image.ProjectionCenter() - center).normalized().dot(forward) >=
                                        std::cos(o.max_yaw_deg * M_PI / 180);
      std::vector<double> d;
      for (int id = 17; facing && id < kNumLandmarks; ++id) {
        const auto it = by_id.find(id);
        if (it == by_id.end()) continue;
        const Eigen::Vector3d pc = image.cam_from_world * it->second;
        if (pc.z() > 0) d.push_back((camera.Project(pc) - points[id]).norm());
      }
      if (static_cast<int>(d.size()) >= o.min_landmarks) {
        std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
        c.landmarks = static_cast<int>(d.size());
        c.median_px = d[d.size() / 2];
      }
    }
    const Intrinsics k = camera.GetIntrinsics();
    c.threshold_px = 0.5 * (k.fx + k.fy) * std::tan(o.max_turn_deg * M_PI / 180);
    out[image_id] = c;
  }
  return out;
}

}  // namespace

std::vector<LandmarkCameraCheck> CheckCamerasWithLandmarks(
    const SparseModel& model, const std::map<int, Landmarks2D>& per_image,
    const LandmarkCameraCheckOptions& o) {
  o.Check();
  // A moved camera also spoils the triangulation the others are judged by, so the view set
  // aside is the one whose absence leaves the others agreeing best; the rest are judged again
  // without it, until every view trusted is within its limit.
  std::set<int> trusted;
  for (const auto& [id, points] : per_image) trusted.insert(id);
  std::map<int, LandmarkCameraCheck> checks = LeaveOneOut(model, per_image, trusted, o);
  std::set<int> moved;
  const auto worst_of = [&](const std::map<int, LandmarkCameraCheck>& c, int except) {
    double worst = 0;
    for (int id : trusted) {
      if (id != except && c.at(id).landmarks > 0) {
        worst = std::max(worst, c.at(id).median_px / c.at(id).threshold_px);
      }
    }
    return worst;
  };
  while (trusted.size() > 3 && worst_of(checks, -1) > 1) {
    int best = -1;
    double best_score = 1e18;
    std::map<int, LandmarkCameraCheck> best_checks;
    for (int candidate : trusted) {
      if (checks[candidate].landmarks == 0) continue;
      std::set<int> rest = trusted;
      rest.erase(candidate);
      std::map<int, LandmarkCameraCheck> alt = LeaveOneOut(model, per_image, rest, o);
      // A removal that leaves views unjudged proves nothing about them.
      int lost = 0;
      for (int id : rest) lost += checks[id].landmarks > 0 && alt[id].landmarks == 0;
      const double score = 1000.0 * lost + worst_of(alt, candidate);
      if (score < best_score) best_score = score, best = candidate, best_checks = std::move(alt);
    }
    // Only a view beyond its own limit is set aside.
    if (best < 0 || best_checks[best].median_px <= best_checks[best].threshold_px) break;
    moved.insert(best);
    trusted.erase(best);
    checks = std::move(best_checks);
  }
  std::vector<LandmarkCameraCheck> out;
  for (auto& [id, c] : checks) {
    c.moved = moved.count(id) > 0;
    out.push_back(c);
  }
  return out;
}

}  // namespace facemvs
