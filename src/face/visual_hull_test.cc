#include "facemvs/face/visual_hull.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"

namespace facemvs {
namespace {

// An ellipsoid the size of a head at the origin, seen from cameras on a ring at 0.6 m.
const Eigen::Vector3d kRadii(0.09, 0.12, 0.1);

MaskedView RingView(double azimuth_deg, double elevation_deg) {
  MaskedView v;
  v.camera = Camera::Create(CameraModel::kPinhole, 640, 480, {600, 600, 320, 240});
  const double a = azimuth_deg * M_PI / 180, e = elevation_deg * M_PI / 180;
  const Eigen::Vector3d centre(0.6 * std::sin(a) * std::cos(e), 0.6 * std::sin(e),
                               0.6 * std::cos(a) * std::cos(e));
  // Looking at the origin, y down in the image.
  const Eigen::Vector3d z = -centre.normalized();
  const Eigen::Vector3d x = Eigen::Vector3d::UnitY().cross(z).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d r;
  r.row(0) = x.transpose();
  r.row(1) = y.transpose();
  r.row(2) = z.transpose();
  v.cam_from_world = Rigid3d(Eigen::Quaterniond(r), -(r * centre));
  // The true silhouette: pixels whose ray meets the ellipsoid.
  v.mask = cv::Mat(480, 640, CV_8U, cv::Scalar(0));
  const Eigen::Vector3d scale = kRadii.cwiseInverse();
  for (int py = 0; py < 480; ++py) {
    for (int px = 0; px < 640; ++px) {
      const Eigen::Vector3d dir =
          r.transpose() * Eigen::Vector3d((px + 0.5 - 320) / 600, (py + 0.5 - 240) / 600, 1);
      const Eigen::Vector3d o = centre.cwiseProduct(scale), d = dir.cwiseProduct(scale);
      const double b = o.dot(d), c = o.squaredNorm() - 1;
      if (b * b - d.squaredNorm() * c >= 0) v.mask.at<uint8_t>(py, px) = 255;
    }
  }
  return v;
}

// A held-out view's mask with background of the subject's colour joined to it (a disc
// touching the outline) is cut back to the silhouette; two other views whose masks miss a
// bite of the subject (GrabCut's misses) do not cut the true subject.
TEST(VisualHull, CutsJoinedBackgroundKeepsTheSubject) {
  std::vector<MaskedView> others;
  for (int i = 0; i < 24; ++i) others.push_back(RingView(-150 + 300.0 * i / 23, (i % 3 - 1) * 12));
  for (int i : {5, 17}) {
    cv::Rect box = cv::boundingRect(others[i].mask);
    cv::circle(others[i].mask, {box.x + box.width / 2, box.y}, 35, cv::Scalar(0), cv::FILLED);
  }
  MaskedView held = RingView(37, 6);
  const cv::Mat truth = held.mask.clone();
  const cv::Rect box = cv::boundingRect(truth);
  cv::Mat joined(truth.size(), CV_8U, cv::Scalar(0));
  cv::circle(joined, {box.x + box.width + 20, box.y + box.height / 2}, 40, cv::Scalar(255),
             cv::FILLED);
  joined &= ~truth;
  held.mask = truth | joined;
  const Eigen::AlignedBox3d world(-1.5 * kRadii, 1.5 * kRadii);
  VisualHullSummary s;
  const cv::Mat cut = CutToVisualHull(held, others, world, VisualHullOptions(), &s);
  const double kept = cv::countNonZero(cut & truth) / static_cast<double>(cv::countNonZero(truth));
  const double left =
      cv::countNonZero(cut & joined) / static_cast<double>(cv::countNonZero(joined));
  std::printf(
      "visual hull of %d views: %.4f of the subject kept, %.3f of the joined background "
      "left (%lld of %lld pixels cut, %.2f s)\n",
      s.views, kept, left, static_cast<long long>(s.pixels_cut),
      static_cast<long long>(s.pixels_in), s.seconds);
  EXPECT_EQ(s.views, 24);
  EXPECT_EQ(s.pixels_in, cv::countNonZero(held.mask));
  EXPECT_EQ(s.pixels_cut, s.pixels_in - cv::countNonZero(cut));
  EXPECT_GE(kept, 0.999);
  EXPECT_LE(left, 0.1);
  // Nothing outside the given mask is added.
  EXPECT_EQ(cv::countNonZero(cut & ~held.mask), 0);

  // Stricter: no tolerance for a missed bite cuts the subject where two views missed it.
  VisualHullOptions strict;
  strict.max_outside_fraction = 0;
  const cv::Mat over = CutToVisualHull(held, others, world, strict);
  EXPECT_LT(cv::countNonZero(over & truth), cv::countNonZero(cut & truth));
}

// Fewer views than min_views judge nothing: the mask comes back as it was.
TEST(VisualHull, TooFewViewsKeepTheMask) {
  MaskedView held = RingView(0, 0);
  cv::rectangle(held.mask, {0, 0, 40, 40}, cv::Scalar(255), cv::FILLED);
  const std::vector<MaskedView> two = {RingView(60, 0), RingView(-60, 0)};
  const cv::Mat cut = CutToVisualHull(held, two, {-kRadii, kRadii}, VisualHullOptions());
  EXPECT_EQ(cv::countNonZero(cut != held.mask), 0);
}

TEST(VisualHull, BadInputThrows) {
  MaskedView held = RingView(0, 0);
  std::vector<MaskedView> others = {RingView(60, 0)};
  VisualHullOptions bad;
  bad.max_outside_fraction = 1;
  EXPECT_THROW(CutToVisualHull(held, others, {-kRadii, kRadii}, bad), Error);
  others[0].mask = cv::Mat(10, 10, CV_8U, cv::Scalar(0));
  EXPECT_THROW(CutToVisualHull(held, others, {-kRadii, kRadii}, VisualHullOptions()), Error);
}

}  // namespace
}  // namespace facemvs
