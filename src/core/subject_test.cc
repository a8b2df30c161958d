#include "facemvs/core/subject.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <set>

#include "facemvs/core/camera.h"
#include "facemvs/core/error.h"
#include "facemvs/core/rigid.h"

namespace facemvs {
namespace {

// A walk-around: 16 cameras 2 m from the origin, 30 degrees above the table, looking at a
// head-sized sphere (radius 0.12 m, centre 0.15 m above the table) standing on a square
// support (half width `support_half`) in the plane y = 0 (y up). Returns the ids of the
// sphere's points; `room` adds scattered points far outside every camera's view of the
// subject.
SparseModel Scene(double support_half, std::set<int64_t>* sphere_ids) {
  SparseModel m;
  Intrinsics k;
  k.fx = k.fy = 1600, k.cx = 400, k.cy = 300;
  m.cameras[1] = Camera::Create(CameraModel::kPinhole, 800, 600, k);
  const Eigen::Vector3d target(0, 0.1, 0);
  for (int i = 0; i < 16; ++i) {
    const double a = 2 * M_PI * i / 16, e = 30 * M_PI / 180;
    Image image;
    image.image_id = i + 1;
    image.camera_id = 1;
    image.name = "view_" + std::to_string(i) + ".png";
    const Eigen::Vector3d centre(2 * std::cos(e) * std::cos(a), 2 * std::sin(e),
                                 2 * std::cos(e) * std::sin(a));
    image.cam_from_world = LookAt(centre, target, Eigen::Vector3d::UnitY());
    m.images[image.image_id] = image;
  }
  std::mt19937 rng(7);
  std::normal_distribution<double> gauss(0, 1);
  std::uniform_real_distribution<double> unit(-1, 1);
  int64_t id = 1;
  const auto add = [&](const Eigen::Vector3d& p) {
    Point3D point;
    point.point3D_id = id;
    point.xyz = p;
    m.points3D[id] = point;
    return id++;
  };
  const Eigen::Vector3d centre(0, 0.15, 0);
  for (int i = 0; i < 3000; ++i) {
    const Eigen::Vector3d d(gauss(rng), gauss(rng), gauss(rng));
    const Eigen::Vector3d p = centre + 0.12 * d.normalized();
    if (p.y() < 0.03) continue;  // the sphere's bottom sits in the support
    sphere_ids->insert(add(p));
  }
  // The support: as dense in points as the sphere's surface (markers, wood grain).
  const int support_points =
      static_cast<int>(3000 * (4 * support_half * support_half) / (4 * M_PI * 0.12 * 0.12));
  for (int i = 0; i < support_points; ++i) {
    add(Eigen::Vector3d(support_half * unit(rng), 0.002 * gauss(rng), support_half * unit(rng)));
  }
  return m;
}

TEST(Subject, TableUnderTheSubjectIsNotTheSubject) {
  std::set<int64_t> sphere;
  const SparseModel table = Scene(0.6, &sphere);  // a table 5x wider than the subject
  const std::vector<int64_t> ids = SubjectPointIds(table, SubjectOptions());
  int on_sphere = 0;
  for (int64_t id : ids) on_sphere += sphere.count(id) > 0;
  EXPECT_EQ(static_cast<size_t>(on_sphere), ids.size()) << "table points kept";
  EXPECT_GT(on_sphere, 0.8 * sphere.size());
}

// A board no wider than what stands on it stays with the subject for the depth stage, and
// goes for the subject's own outline (its held-out masks).
TEST(Subject, NarrowBoardStaysUnlessAskedToGo) {
  std::set<int64_t> sphere;
  const SparseModel board = Scene(0.2, &sphere);
  const std::vector<int64_t> kept = SubjectPointIds(board, SubjectOptions());
  EXPECT_GT(kept.size(), sphere.size() + 500) << "the board went";
  SubjectOptions outline;
  outline.keep_narrow_support = false;
  outline.cut_tolerances = 1.5;
  const std::vector<int64_t> ids = SubjectPointIds(board, outline);
  int on_sphere = 0;
  for (int64_t id : ids) on_sphere += sphere.count(id) > 0;
  EXPECT_EQ(static_cast<size_t>(on_sphere), ids.size()) << "board points kept";
  EXPECT_GT(on_sphere, 0.8 * sphere.size());
}

TEST(Subject, BadOptions) {
  SubjectOptions o;
  o.cut_tolerances = 0.5;
  EXPECT_THROW(o.Check(), Error);
}

}  // namespace
}  // namespace facemvs
