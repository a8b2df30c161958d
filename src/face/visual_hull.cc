#include "facemvs/face/visual_hull.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"

namespace facemvs {

void VisualHullOptions::Check() const {
  if (tolerance_px < 0 || !(max_outside_fraction >= 0 && max_outside_fraction < 1) ||
      min_views < 1 || max_steps < 1) {
    ThrowError(
        "Visual hull options: the tolerance must be >= 0 pixels, the outside share 0 to "
        "below 1, at least 1 view and 1 step.");
  }
}

namespace {

// One other view: where a world point falls in its (widened) mask.
struct HullTest {
  Eigen::Matrix3d r;
  Eigen::Vector3d t;
  const Camera* camera = nullptr;
  bool pinhole = true;
  Intrinsics k;
  cv::Mat mask;

  // -1: the view does not frame the point; 0: outside its mask; 1: inside.
  int Test(const Eigen::Vector3d& point_in_world) const {
    const Eigen::Vector3d p = r * point_in_world + t;
    if (!(p.z() > 0)) return -1;
    const Eigen::Vector2d uv =
        pinhole ? Eigen::Vector2d(k.fx * p.x() / p.z() + k.cx, k.fy * p.y() / p.z() + k.cy)
                : camera->Project(p);
    if (!(uv.x() >= 0 && uv.y() >= 0 && uv.x() < mask.cols && uv.y() < mask.rows)) return -1;
    return mask.at<uint8_t>(static_cast<int>(uv.y()), static_cast<int>(uv.x())) > 0 ? 1 : 0;
  }
};

// Entry and exit of the ray origin + s * dir in the box; false when it misses.
bool ClipToBox(const Eigen::AlignedBox3d& box, const Eigen::Vector3d& origin,
               const Eigen::Vector3d& dir, double* s0, double* s1) {
  double lo = 0, hi = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (std::abs(dir[a]) < 1e-300) {
      if (origin[a] < box.min()[a] || origin[a] > box.max()[a]) return false;
      continue;
    }
    double u = (box.min()[a] - origin[a]) / dir[a], v = (box.max()[a] - origin[a]) / dir[a];
    if (u > v) std::swap(u, v);
    lo = std::max(lo, u);
    hi = std::min(hi, v);
  }
  *s0 = lo;
  *s1 = hi;
  return hi > lo;
}

}  // namespace

cv::Mat CutToVisualHull(const MaskedView& view, const std::vector<MaskedView>& others,
                        const Eigen::AlignedBox3d& box, const VisualHullOptions& o,
                        VisualHullSummary* summary) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  const auto check_mask = [](const MaskedView& v) {
    if (v.mask.type() != CV_8U || v.mask.rows != v.camera.height || v.mask.cols != v.camera.width) {
      ThrowError("A mask of ", v.mask.cols, "x", v.mask.rows, " pixels does not fit its ",
                 v.camera.width, "x", v.camera.height, " camera (8-bit, one per pixel).");
    }
  };
  check_mask(view);
  const Eigen::Matrix3d r = view.cam_from_world.rotation.toRotationMatrix();
  const Eigen::Vector3d centre = view.cam_from_world.Inverse().translation;
  const Eigen::Vector3d axis = r.row(2).transpose();

  // The most oblique views first: they carve the most, so a point outside fails soonest.
  std::vector<HullTest> tests;
  std::vector<double> obliqueness;
  double step = std::numeric_limits<double>::infinity();
  for (const MaskedView& v : others) {
    if (v.mask.empty()) continue;
    check_mask(v);
    HullTest t;
    t.r = v.cam_from_world.rotation.toRotationMatrix();
    t.t = v.cam_from_world.translation;
    t.camera = &v.camera;
    t.pinhole = !v.camera.HasDistortion();
    t.k = v.camera.GetIntrinsics();
    t.mask = v.mask > 0;
    if (o.tolerance_px > 0) {
      const int d = 2 * o.tolerance_px + 1;
      cv::dilate(t.mask, t.mask, cv::getStructuringElement(cv::MORPH_ELLIPSE, {d, d}));
    }
    // A pixel of this view at the box's centre, in world units: the step that moves the
    // point about a pixel in the finest view.
    const double z = (t.r * box.center() + t.t).z();
    if (z > 0) step = std::min(step, z / std::max(t.k.fx, t.k.fy));
    obliqueness.push_back(std::abs(axis.dot(t.r.row(2).transpose())));
    tests.push_back(std::move(t));
  }
  std::vector<int> order(tests.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return obliqueness[a] < obliqueness[b]; });
  std::vector<const HullTest*> ordered;
  for (int i : order) ordered.push_back(&tests[i]);
  const int allowed = static_cast<int>(std::floor(o.max_outside_fraction * ordered.size()));

  cv::Mat out(view.mask.size(), CV_8U, cv::Scalar(0));
  std::atomic<int64_t> in{0}, cut{0};
  const bool judged = static_cast<int>(ordered.size()) >= o.min_views && std::isfinite(step);
  // Whether a world point is in the hull (or cannot be judged).
  const auto in_hull = [&](const Eigen::Vector3d& p) {
    int framed = 0, outside = 0;
    for (const HullTest* t : ordered) {
      const int hit = t->Test(p);
      if (hit < 0) continue;
      ++framed;
      if (hit == 0 && ++outside > allowed) return false;
    }
    return framed < o.min_views || outside <= o.max_outside_fraction * framed;
  };
  cv::parallel_for_(cv::Range(0, view.mask.rows), [&](const cv::Range& rows) {
    int64_t in_here = 0, cut_here = 0;
    for (int y = rows.start; y < rows.end; ++y) {
      // Where the previous pixel's ray entered the hull: its neighbour's ray nearly always
      // meets the hull there too, which spares the march through the space in front.
      double last = -1;
      for (int x = 0; x < view.mask.cols; ++x) {
        if (view.mask.at<uint8_t>(y, x) == 0) continue;
        ++in_here;
        if (!judged) {
          out.at<uint8_t>(y, x) = 255;
          continue;
        }
        const Eigen::Vector2d n = view.camera.CamFromImg(Eigen::Vector2d(x + 0.5, y + 0.5));
        const Eigen::Vector3d dir = (r.transpose() * Eigen::Vector3d(n.x(), n.y(), 1)).normalized();
        double s0 = 0, s1 = 0;
        bool inside = false;
        if (ClipToBox(box, centre, dir, &s0, &s1)) {
          if (last > s0 && last < s1 && in_hull(centre + last * dir)) {
            inside = true;
          } else {
            const int steps =
                std::clamp(static_cast<int>(std::ceil((s1 - s0) / step)), 1, o.max_steps);
            const double ds = (s1 - s0) / steps;
            for (int k = 0; k < steps && !inside; ++k) {
              const double s = s0 + (k + 0.5) * ds;
              if (in_hull(centre + s * dir)) inside = true, last = s;
            }
          }
        }
        if (inside) {
          out.at<uint8_t>(y, x) = 255;
        } else {
          ++cut_here;
        }
      }
    }
    in += in_here;
    cut += cut_here;
  });
  if (summary) {
    summary->views = static_cast<int>(ordered.size());
    summary->pixels_in = in;
    summary->pixels_cut = cut;
    summary->seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  return out;
}

}  // namespace facemvs
