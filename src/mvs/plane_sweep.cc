#include "facemvs/mvs/plane_sweep.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"
#include "sweep_kernel.h"
#include "view_selection.h"

namespace facemvs {
namespace {

using mvs_internal::ToGrayFloat;

// Window mean and variance of a centred image, summed in double precision so that the
// variance of smooth skin (std ~ 0.004) does not drown in rounding.
void WindowStats(const cv::Mat& image, int window, cv::Mat* mean, cv::Mat* var) {
  cv::Mat image64, mean64, sq64;
  image.convertTo(image64, CV_64F);
  cv::boxFilter(image64, mean64, CV_64F, cv::Size(window, window), cv::Point(-1, -1), true,
                cv::BORDER_REFLECT);
  cv::boxFilter(image64.mul(image64), sq64, CV_64F, cv::Size(window, window), cv::Point(-1, -1),
                true, cv::BORDER_REFLECT);
  mean64.convertTo(*mean, CV_32F);
  cv::Mat var64 = cv::max(sq64 - mean64.mul(mean64), 0.0);
  var64.convertTo(*var, CV_32F);
}

// The warp of every source for the kernel: reference pixel index -> source pixel index at
// inverse depth w is the dehomogenised m x + w b (a fronto-parallel plane at depth 1/w,
// or per pixel the point at that depth on the pixel's ray).
internal::SweepSource MakeSource(const SparseModel& model, const Image& ref, int source_id,
                                 const cv::Mat& gray) {
  const Image& src = model.images.at(source_id);
  const Rigid3d src_from_ref = src.cam_from_world * ref.cam_from_world.Inverse();
  Eigen::Matrix3d to_index = Eigen::Matrix3d::Identity(), from_index = Eigen::Matrix3d::Identity();
  to_index(0, 2) = to_index(1, 2) = -0.5;
  from_index(0, 2) = from_index(1, 2) = 0.5;
  const Eigen::Matrix3d ks = model.CameraOf(src).CalibrationMatrix();
  internal::SweepSource s;
  s.gray = gray;
  s.m = to_index * ks * src_from_ref.rotation.toRotationMatrix() *
        model.CameraOf(ref).CalibrationMatrix().inverse() * from_index;
  s.b = to_index * ks * src_from_ref.translation;
  return s;
}

// Parabola through the costs either side of the winner: the sub-hypothesis offset in
// [-0.5, 0.5].
double ParabolicOffset(float before, float best, float after) {
  const float curvature = before - 2 * best + after;
  return curvature > 1e-7f ? std::clamp(0.5 * (before - after) / curvature, -0.5, 0.5) : 0.0;
}

}  // namespace

void PlaneSweepOptions::Check() const {
  if (num_planes < 8) ThrowError("--planes must be at least 8.");
  if (window < 3 || window % 2 == 0 || window > 31) ThrowError("--window must be odd, 3 to 31.");
  if (num_sources < 1 || best_k < 1) ThrowError("--views and best-k must be at least 1.");
  if (!(min_angle_deg >= 0 && max_angle_deg > min_angle_deg)) {
    ThrowError("The triangulation angle range must be increasing.");
  }
}

void ConsistencyOptions::Check() const {
  if (!(max_reprojection_px > 0) || !(max_relative_depth > 0) || min_consistent < 1) {
    ThrowError("Consistency tolerances must be positive.");
  }
}

std::vector<int> SelectSourceViews(const SparseModel& model, int ref_image_id,
                                   const PlaneSweepOptions& options) {
  const Image& ref = model.images.at(ref_image_id);
  std::vector<std::pair<double, int>> candidates;
  for (const auto& [id, image] : model.images) {
    if (id == ref_image_id) continue;
    const double angle =
        std::acos(std::clamp(ref.ViewingDirection().dot(image.ViewingDirection()), -1.0, 1.0)) *
        180 / M_PI;
    if (angle < options.min_angle_deg || angle > options.max_angle_deg) continue;
    candidates.emplace_back(std::abs(angle - 15.0), id);
  }
  return mvs_internal::BestCandidates(std::move(candidates), options.num_sources);
}

DepthMapResult ComputeDepthMap(const SparseModel& model, const std::map<int, cv::Mat>& images,
                               int ref_image_id, const std::vector<int>& sources,
                               const DepthRange& range, const PlaneSweepOptions& o,
                               const cv::Mat& mask) {
  o.Check();
  if (sources.empty()) ThrowError("A depth map needs at least one source view.");
  if (!(range.min_depth > 0 && range.max_depth > range.min_depth)) {
    ThrowError("The depth range [", range.min_depth, ", ", range.max_depth, "] is invalid.");
  }
  const Image& ref = model.images.at(ref_image_id);
  internal::SweepInput in;
  in.ref = ToGrayFloat(images.at(ref_image_id)) - 0.5f;
  FACEMVS_CHECK(mask.empty() || mask.size() == in.ref.size());
  WindowStats(in.ref, o.window, &in.ref_mean, &in.ref_var);
  in.window = o.window;
  in.best_k = o.best_k;
  for (int s : sources) {
    in.sources.push_back(MakeSource(model, ref, s, ToGrayFloat(images.at(s)) - 0.5f));
  }
  // Depth only where the window has texture (and inside the mask): plain backgrounds and
  // flat skin patches cost nothing.
  cv::Mat textured;
  cv::sqrt(in.ref_var, textured);
  in.active = textured >= o.min_texture;
  if (!mask.empty()) in.active.setTo(0, mask == 0);

  // Pass 1: fronto-parallel planes, uniform in inverse depth.
  const double inv_near = 1 / range.min_depth, inv_far = 1 / range.max_depth;
  const double spacing = (inv_near - inv_far) / (o.num_planes - 1);
  in.num_hypotheses = o.num_planes;
  for (int p = 0; p < o.num_planes; ++p) in.offsets.push_back(inv_far + spacing * p);
  const internal::SweepOutput first = internal::Sweep(in);
  DepthMapResult result;
  result.evaluations = first.evaluations;
  result.depth = cv::Mat(in.ref.size(), CV_32F, cv::Scalar(0));
  for (int y = 0; y < in.ref.rows; ++y) {
    for (int x = 0; x < in.ref.cols; ++x) {
      const int p = first.best.at<int>(y, x);
      const float c = first.cost.at<float>(y, x);
      if (p <= 0 || p >= o.num_planes - 1 || c > o.max_cost) continue;
      const double offset = ParabolicOffset(first.cost_before.at<float>(y, x), c,
                                            first.cost_after.at<float>(y, x));
      result.depth.at<float>(y, x) = static_cast<float>(1 / (inv_far + spacing * (p + offset)));
    }
  }

  // Pass 2: hypotheses along the smoothed first-pass surface, which follows slant and
  // curvature within the window (a per-pixel warp), in quarter-plane steps.
  const cv::Mat valid = result.depth > 0;
  cv::Mat surface;
  {
    cv::Mat weight, depth_sum, w;
    valid.convertTo(w, CV_32F, 1.0 / 255);
    cv::GaussianBlur(result.depth, depth_sum, cv::Size(0, 0), 2.0);
    cv::GaussianBlur(w, weight, cv::Size(0, 0), 2.0);
    cv::divide(depth_sum, cv::max(weight, 1e-6), surface);
  }
  in.base_inverse_depth = cv::Mat(in.ref.size(), CV_32F, cv::Scalar(inv_far));
  for (int y = 0; y < in.ref.rows; ++y) {
    for (int x = 0; x < in.ref.cols; ++x) {
      if (valid.at<uchar>(y, x)) in.base_inverse_depth.at<float>(y, x) = 1 / surface.at<float>(y, x);
    }
  }
  const int steps = 9;
  const double step = 0.25 * spacing;
  in.active = valid;
  in.num_hypotheses = steps;
  in.offsets.clear();
  for (int k = 0; k < steps; ++k) in.offsets.push_back((k - steps / 2) * step);
  const internal::SweepOutput second = internal::Sweep(in);
  result.evaluations += second.evaluations;
  result.cost = cv::Mat(in.ref.size(), CV_32F, cv::Scalar(2));
  result.depth.setTo(0);
  for (int y = 0; y < in.ref.rows; ++y) {
    for (int x = 0; x < in.ref.cols; ++x) {
      const int k = second.best.at<int>(y, x);
      const float c = second.cost.at<float>(y, x);
      if (k <= 0 || k >= steps - 1 || c > o.max_cost) continue;
      const double offset = ParabolicOffset(second.cost_before.at<float>(y, x), c,
                                            second.cost_after.at<float>(y, x));
      result.depth.at<float>(y, x) = static_cast<float>(
          1 / (in.base_inverse_depth.at<float>(y, x) + (k + offset - steps / 2) * step));
      result.cost.at<float>(y, x) = c;
    }
  }
  return result;
}

cv::Mat FilterConsistent(const SparseModel& model, const std::map<int, cv::Mat>& depths,
                         int ref_image_id, const std::vector<int>& sources,
                         const ConsistencyOptions& o, ConsistencyGraph* graph) {
  o.Check();
  const Image& ref = model.images.at(ref_image_id);
  const Camera& ref_cam = model.CameraOf(ref);
  const cv::Mat& depth = depths.at(ref_image_id);
  cv::Mat out = cv::Mat::zeros(depth.size(), CV_32F);
  const Eigen::Matrix3d kr = ref_cam.CalibrationMatrix(), kr_inv = kr.inverse();
  struct Src {
    Eigen::Matrix3d k, k_inv, r;
    Eigen::Vector3d t;
    const cv::Mat* depth;
    int image_id;
  };
  std::vector<Src> srcs;
  for (int s : sources) {
    auto it = depths.find(s);
    if (it == depths.end()) continue;
    const Image& image = model.images.at(s);
    const Rigid3d src_from_ref = image.cam_from_world * ref.cam_from_world.Inverse();
    const Eigen::Matrix3d ks = model.CameraOf(image).CalibrationMatrix();
    srcs.push_back({ks, ks.inverse(), src_from_ref.rotation.toRotationMatrix(),
                    src_from_ref.translation, &it->second, s});
  }
  const int min_consistent =
      o.fewer_for_few_sources
          ? std::min(o.min_consistent, std::max(1, static_cast<int>(srcs.size()) - 2))
          : o.min_consistent;
  std::vector<ConsistencyGraph> rows(graph ? depth.rows : 0);
  cv::parallel_for_(cv::Range(0, depth.rows), [&](const cv::Range& range) {
    std::vector<int32_t> confirming;
    for (int y = range.start; y < range.end; ++y) {
      for (int x = 0; x < depth.cols; ++x) {
        const float d = depth.at<float>(y, x);
        if (d <= 0) continue;
        const Eigen::Vector3d pixel(x + 0.5, y + 0.5, 1);
        const Eigen::Vector3d point = d * (kr_inv * pixel);
        int consistent = 0;
        confirming.clear();
        for (const Src& s : srcs) {
          const Eigen::Vector3d ps = s.r * point + s.t;
          if (ps.z() <= 0) continue;
          const Eigen::Vector3d q = s.k * ps / ps.z();
          const int sx = static_cast<int>(std::floor(q.x())), sy = static_cast<int>(std::floor(q.y()));
          if (sx < 0 || sy < 0 || sx >= s.depth->cols || sy >= s.depth->rows) continue;
          const float ds = s.depth->at<float>(sy, sx);
          if (ds <= 0) continue;
          const Eigen::Vector3d back_src = ds * (s.k_inv * Eigen::Vector3d(q.x(), q.y(), 1));
          const Eigen::Vector3d back_ref = s.r.transpose() * (back_src - s.t);
          const Eigen::Vector3d reproj = kr * back_ref / back_ref.z();
          if ((reproj.head<2>() - pixel.head<2>()).norm() > o.max_reprojection_px) continue;
          if (std::abs(back_ref.z() - d) > o.max_relative_depth * d) continue;
          ++consistent;
          confirming.push_back(s.image_id);
        }
        if (consistent >= min_consistent) {
          out.at<float>(y, x) = d;
          if (graph) rows[y].Add(x, y, confirming);
        }
      }
    }
  });
  if (graph) {
    graph->width = depth.cols;
    graph->height = depth.rows;
    graph->data.clear();
    for (const ConsistencyGraph& row : rows) {
      graph->data.insert(graph->data.end(), row.data.begin(), row.data.end());
    }
  }
  return out;
}

cv::Mat NormalsFromDepth(const Camera& camera, const cv::Mat& depth) {
  const Eigen::Matrix3d k_inv = camera.CalibrationMatrix().inverse();
  cv::Mat normals(depth.size(), CV_32FC3, cv::Scalar::all(0));
  const auto point = [&](int x, int y) {
    return Eigen::Vector3d(depth.at<float>(y, x) * (k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1)));
  };
  for (int y = 1; y + 1 < depth.rows; ++y) {
    for (int x = 1; x + 1 < depth.cols; ++x) {
      if (depth.at<float>(y, x) <= 0 || depth.at<float>(y, x - 1) <= 0 ||
          depth.at<float>(y, x + 1) <= 0 || depth.at<float>(y - 1, x) <= 0 ||
          depth.at<float>(y + 1, x) <= 0) {
        continue;
      }
      Eigen::Vector3d n = (point(x + 1, y) - point(x - 1, y)).cross(point(x, y + 1) - point(x, y - 1));
      if (n.norm() <= 0) continue;
      n.normalize();
      if (n.dot(point(x, y)) > 0) n = -n;  // towards the camera
      normals.at<cv::Vec3f>(y, x) = cv::Vec3f(n.x(), n.y(), n.z());
    }
  }
  return normals;
}

}  // namespace facemvs
