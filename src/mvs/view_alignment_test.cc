#include "facemvs/mvs/view_alignment.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "facemvs/core/error.h"

namespace facemvs {
namespace {

// A face-sized bumpy dome, z = h(x, y), |x|, |y| < 0.1 m, facing the cameras at negative z.
double Height(double x, double y) {
  return 0.02 * std::cos(25 * x) * std::cos(20 * y) + 1.5 * (x * x + y * y);
}
Eigen::Vector3d Normal(double x, double y) {
  const double hx = -0.5 * std::sin(25 * x) * std::cos(20 * y) + 3 * x;
  const double hy = -0.4 * std::cos(25 * x) * std::sin(20 * y) + 3 * y;
  return Eigen::Vector3d(hx, hy, -1).normalized();
}

// A camera 0.5 m from the origin, `deg` round the y axis, looking at the origin.
Rigid3d CamFromWorld(double deg) {
  const double a = deg * M_PI / 180;
  const Eigen::Vector3d center(0.5 * std::sin(a), 0, -0.5 * std::cos(a));
  const Eigen::Vector3d z = -center.normalized();
  const Eigen::Vector3d x = Eigen::Vector3d::UnitY().cross(z).normalized();
  Eigen::Matrix3d r;
  r.row(0) = x;
  r.row(1) = z.cross(x);
  r.row(2) = z;
  const Eigen::Quaterniond q(r);
  return {q, -(q * center)};
}

struct Capture {
  SparseModel truth, model;  // the model's poses are the ones to correct
  std::map<int, ViewCloud> clouds;
};

// Six views 16 degrees apart, `points` surface samples each with 0.1 mm of depth noise; view
// `off`'s pose in the model carries `error` (a world motion applied before the true pose).
Capture MakeCapture(int points, int off, const Rigid3d& error) {
  Capture c;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> coord(-0.1, 0.1);
  std::normal_distribution<double> noise(0, 1e-4);
  for (int v = 0; v < 6; ++v) {
    Image image;
    image.image_id = v + 1;
    image.name = "view_" + std::to_string(v) + ".png";
    image.cam_from_world = CamFromWorld(-40 + 16 * v);
    c.truth.images[image.image_id] = image;
    if (v == off) image.cam_from_world = image.cam_from_world * error;
    c.model.images[image.image_id] = image;
    const Rigid3d& cam_from_world = c.truth.images.at(image.image_id).cam_from_world;
    const Eigen::Vector3d center = cam_from_world.Inverse().translation;
    ViewCloud& cloud = c.clouds[image.image_id];
    while (static_cast<int>(cloud.points.size()) < points) {
      const double x = coord(rng), y = coord(rng);
      const Eigen::Vector3d p(x, y, Height(x, y)), n = Normal(x, y);
      if (n.dot(center - p) <= 0) continue;
      Eigen::Vector3d q = cam_from_world * p;
      q *= 1 + noise(rng) / q.z();
      cloud.points.push_back(q);
      cloud.normals.push_back(cam_from_world.rotation * n);
    }
  }
  return c;
}

// Degrees and metres by which view v's pose relative to view 0 differs from the truth.
std::pair<double, double> RelativeError(const SparseModel& truth, const SparseModel& model, int v) {
  const auto relative = [v](const SparseModel& m) {
    return m.images.at(v).cam_from_world * m.images.at(1).cam_from_world.Inverse();
  };
  const Rigid3d d = relative(model) * relative(truth).Inverse();
  return {Eigen::AngleAxisd(d.rotation).angle() * 180 / M_PI, d.translation.norm()};
}

// 40,000 points per view, view 3's pose off by 0.5 degrees about a slanted axis through the
// subject and 1.4 mm: a subject's sway.
Capture SwayCapture() {
  const Rigid3d error(Eigen::Quaterniond(Eigen::AngleAxisd(
                          0.5 * M_PI / 180, Eigen::Vector3d(0.3, 1, 0.2).normalized())),
                      Eigen::Vector3d(1e-3, -5e-4, 8e-4));
  return MakeCapture(40000, 3, error);
}

// Applies the corrections; every view must then sit where it belongs relative to view 1.
void ExpectSwayTakenOut(const std::map<int, Rigid3d>& corrections, Capture* c) {
  for (auto& [id, image] : c->model.images) {
    image.cam_from_world = image.cam_from_world * corrections.at(id).Inverse();
  }
  for (int v = 2; v <= 6; ++v) {
    const auto [deg, metres] = RelativeError(c->truth, c->model, v);
    EXPECT_LT(deg, 0.03) << "view " << v;
    EXPECT_LT(metres, 1e-4) << "view " << v;
  }
}

TEST(ViewAlignment, TakesOutOneViewsPoseError) {
  Capture c = SwayCapture();
  EXPECT_GT(RelativeError(c.truth, c.model, 4).first, 0.45);
  ViewAlignmentSummary s;
  const std::map<int, Rigid3d> corrections = AlignViews(c.model, c.clouds, {}, &s);
  EXPECT_EQ(s.views, 6);
  EXPECT_EQ(s.aligned, 6);
  // The median is over all views' pairs, most of them right from the start: the 0.1 mm
  // depth noise sets its floor.
  EXPECT_LT(s.residual_after, 0.9 * s.residual_before);
  EXPECT_LT(s.residual_after, 1e-4);
  ExpectSwayTakenOut(corrections, &c);
}

// Partners for every 4th point of 40,000 per view: the same sway comes out as well.
TEST(ViewAlignment, EveryKthPointOfLargeClouds) {
  Capture c = SwayCapture();
  ViewAlignmentOptions o;
  o.max_points_per_view = 10000;
  ViewAlignmentSummary s;
  const std::map<int, Rigid3d> corrections = AlignViews(c.model, c.clouds, o, &s);
  EXPECT_EQ(s.aligned, 6);
  EXPECT_EQ(s.points, 6u * 10000);
  ExpectSwayTakenOut(corrections, &c);
  o.max_points_per_view = 0;
  AlignViews(c.model, c.clouds, o, &s);
  EXPECT_EQ(s.points, 6u * 40000);
  o.max_points_per_view = -1;
  EXPECT_THROW(AlignViews(c.model, c.clouds, o), Error);
}

TEST(ViewAlignment, RightPosesStayPut) {
  Capture c = MakeCapture(20000, -1, Rigid3d());
  ViewAlignmentSummary s;
  const std::map<int, Rigid3d> corrections = AlignViews(c.model, c.clouds, {}, &s);
  EXPECT_EQ(s.aligned, 6);
  for (const auto& [id, correction] : corrections) {
    EXPECT_LT(Eigen::AngleAxisd(correction.rotation).angle() * 180 / M_PI, 0.02) << id;
    EXPECT_LT(correction.translation.norm(), 5e-5) << id;
  }
}

TEST(ViewAlignment, TooFewPointsOrBadOptions) {
  Capture c = MakeCapture(40, -1, Rigid3d());  // under the 50 points a view needs
  ViewAlignmentSummary s;
  for (const auto& [id, correction] : AlignViews(c.model, c.clouds, {}, &s)) {
    EXPECT_EQ(correction.rotation.coeffs(), Eigen::Quaterniond::Identity().coeffs()) << id;
    EXPECT_EQ(correction.translation, Eigen::Vector3d::Zero()) << id;
  }
  EXPECT_EQ(s.views, 0);
  ViewAlignmentOptions o;
  o.iterations = 0;
  EXPECT_THROW(AlignViews(c.model, c.clouds, o), Error);
}

}  // namespace
}  // namespace facemvs
