#include "facemvs/mvs/plane_sweep.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"

namespace facemvs {
namespace {

Eigen::Matrix3d K(const Camera& camera) {
  const Intrinsics k = camera.GetIntrinsics();
  Eigen::Matrix3d m;
  m << k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1;
  return m;
}

cv::Mat ToGrayFloat(const cv::Mat& image) {
  cv::Mat gray = image;
  if (image.channels() == 3) cv::cvtColor(image, gray, cv::COLOR_BGR2GRAY);
  cv::Mat out;
  gray.convertTo(out, CV_32F, gray.depth() == CV_8U ? 1.0 / 255 : 1.0);
  return out;
}

struct WindowStats {
  cv::Mat mean, var;
};

WindowStats Stats(const cv::Mat& image, int window) {
  WindowStats s;
  cv::boxFilter(image, s.mean, CV_32F, cv::Size(window, window));
  cv::Mat sq;
  cv::boxFilter(image.mul(image), sq, CV_32F, cv::Size(window, window));
  s.var = sq - s.mean.mul(s.mean);
  return s;
}

// 1 - ZNCC between the reference and a warped source over every window; 2 where the warp
// left the source image.
cv::Mat ZnccCost(const cv::Mat& ref, const WindowStats& ref_stats, const cv::Mat& warped,
                 const cv::Mat& warped_valid, int window) {
  const cv::Size w(window, window);
  cv::Mat ms, mss, mrs, valid;
  cv::boxFilter(warped, ms, CV_32F, w);
  cv::boxFilter(warped.mul(warped), mss, CV_32F, w);
  cv::boxFilter(ref.mul(warped), mrs, CV_32F, w);
  cv::boxFilter(warped_valid, valid, CV_32F, w);
  cv::Mat var_s = mss - ms.mul(ms);
  cv::Mat cov = mrs - ref_stats.mean.mul(ms);
  cv::Mat denom;
  cv::sqrt(cv::max(ref_stats.var.mul(var_s), 1e-12), denom);
  cv::Mat cost = 1.0f - cov / denom;
  cost.setTo(2.0f, valid < 0.999f);
  cost.setTo(2.0f, var_s < 1e-8f);
  return cost;
}

// The mean of the best k of the given per-source costs, per pixel.
cv::Mat BestK(const std::vector<cv::Mat>& costs, int k) {
  cv::Mat out(costs[0].size(), CV_32F);
  const int n = static_cast<int>(costs.size());
  k = std::min(k, n);
  cv::parallel_for_(cv::Range(0, out.rows), [&](const cv::Range& range) {
    std::vector<float> v(n);
    for (int y = range.start; y < range.end; ++y) {
      float* o = out.ptr<float>(y);
      for (int x = 0; x < out.cols; ++x) {
        for (int i = 0; i < n; ++i) v[i] = costs[i].ptr<float>(y)[x];
        std::partial_sort(v.begin(), v.begin() + k, v.end());
        float sum = 0;
        for (int i = 0; i < k; ++i) sum += v[i];
        o[x] = sum / k;
      }
    }
  });
  return out;
}

// The source pixel (OpenCV convention, centres at integers) of each reference pixel at
// per-pixel depth `depth`.
void DepthWarpMaps(const Camera& ref_cam, const Rigid3d& ref_pose, const Camera& src_cam,
                   const Rigid3d& src_pose, const cv::Mat& depth, cv::Mat* map_x, cv::Mat* map_y) {
  const Eigen::Matrix3d kr_inv = K(ref_cam).inverse(), ks = K(src_cam);
  const Rigid3d src_from_ref = src_pose * ref_pose.Inverse();
  const Eigen::Matrix3d r = src_from_ref.rotation.toRotationMatrix();
  const Eigen::Vector3d t = src_from_ref.translation;
  map_x->create(depth.size(), CV_32F);
  map_y->create(depth.size(), CV_32F);
  cv::parallel_for_(cv::Range(0, depth.rows), [&](const cv::Range& range) {
    for (int y = range.start; y < range.end; ++y) {
      for (int x = 0; x < depth.cols; ++x) {
        const double d = depth.at<float>(y, x);
        const Eigen::Vector3d p = ks * (r * (d * (kr_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1))) + t);
        map_x->at<float>(y, x) = static_cast<float>(p.x() / p.z() - 0.5);
        map_y->at<float>(y, x) = static_cast<float>(p.y() / p.z() - 0.5);
      }
    }
  });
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
  std::sort(candidates.begin(), candidates.end());
  std::vector<int> out;
  for (size_t i = 0; i < candidates.size() && static_cast<int>(i) < options.num_sources; ++i) {
    out.push_back(candidates[i].second);
  }
  return out;
}

DepthMapResult ComputeDepthMap(const SparseModel& model, const std::map<int, cv::Mat>& images,
                               int ref_image_id, const std::vector<int>& sources,
                               const DepthRange& range, const PlaneSweepOptions& o) {
  o.Check();
  if (sources.empty()) ThrowError("A depth map needs at least one source view.");
  if (!(range.min_depth > 0 && range.max_depth > range.min_depth)) {
    ThrowError("The depth range [", range.min_depth, ", ", range.max_depth, "] is invalid.");
  }
  const Image& ref = model.images.at(ref_image_id);
  const Camera& ref_cam = model.CameraOf(ref);
  const cv::Mat ref_gray = ToGrayFloat(images.at(ref_image_id));
  const WindowStats ref_stats = Stats(ref_gray, o.window);
  std::vector<cv::Mat> src_gray;
  for (int s : sources) src_gray.push_back(ToGrayFloat(images.at(s)));
  const cv::Mat ones(src_gray[0].size(), CV_32F, cv::Scalar(1));

  // Pass 1: fronto-parallel planes, uniform in inverse depth.
  const double inv_near = 1 / range.min_depth, inv_far = 1 / range.max_depth;
  const auto inverse_depth = [&](double plane) {
    return inv_far + (inv_near - inv_far) * plane / (o.num_planes - 1);
  };
  const cv::Size size = ref_gray.size();
  cv::Mat best_cost(size, CV_32F, cv::Scalar(1e9)), best_plane(size, CV_32S, cv::Scalar(-1));
  cv::Mat cost_before(size, CV_32F, cv::Scalar(2)), cost_after(size, CV_32F, cv::Scalar(2));
  cv::Mat previous;
  const Eigen::Matrix3d kr_inv = K(ref_cam).inverse();
  Eigen::Matrix3d to_cv = Eigen::Matrix3d::Identity(), from_cv = Eigen::Matrix3d::Identity();
  to_cv(0, 2) = to_cv(1, 2) = -0.5;
  from_cv(0, 2) = from_cv(1, 2) = 0.5;
  for (int p = 0; p < o.num_planes; ++p) {
    const double d = 1 / inverse_depth(p);
    // Sources in parallel (OpenCV runs the calls nested inside serially).
    std::vector<cv::Mat> costs(sources.size());
    cv::parallel_for_(cv::Range(0, static_cast<int>(sources.size())), [&](const cv::Range& r) {
      for (int s = r.start; s < r.end; ++s) {
        const Image& src = model.images.at(sources[s]);
        const Rigid3d src_from_ref = src.cam_from_world * ref.cam_from_world.Inverse();
        const Eigen::Matrix3d h =
            to_cv * K(model.CameraOf(src)) *
            (src_from_ref.rotation.toRotationMatrix() +
             src_from_ref.translation * Eigen::RowVector3d(0, 0, 1) / d) *
            kr_inv * from_cv;
        cv::Mat hm(3, 3, CV_64F);
        for (int i = 0; i < 3; ++i) {
          for (int j = 0; j < 3; ++j) hm.at<double>(i, j) = h(i, j);
        }
        cv::Mat warped, valid;
        cv::warpPerspective(src_gray[s], warped, hm, size, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                            cv::BORDER_CONSTANT, cv::Scalar(0));
        cv::warpPerspective(ones, valid, hm, size, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                            cv::BORDER_CONSTANT, cv::Scalar(0));
        costs[s] = ZnccCost(ref_gray, ref_stats, warped, valid, o.window);
      }
    });
    const cv::Mat cost = BestK(costs, o.best_k);
    for (int y = 0; y < size.height; ++y) {
      const float* c = cost.ptr<float>(y);
      float* bc = best_cost.ptr<float>(y);
      int* bp = best_plane.ptr<int>(y);
      float* before = cost_before.ptr<float>(y);
      float* after = cost_after.ptr<float>(y);
      for (int x = 0; x < size.width; ++x) {
        if (bp[x] == p - 1 && p > 0) after[x] = c[x];
        if (c[x] < bc[x]) {
          bc[x] = c[x];
          bp[x] = p;
          before[x] = p > 0 ? previous.ptr<float>(y)[x] : 2.0f;
          after[x] = 2.0f;
        }
      }
    }
    previous = cost;
  }
  // Winner take all with a parabola through the neighbouring planes.
  DepthMapResult result;
  result.depth = cv::Mat(size, CV_32F, cv::Scalar(0));
  result.cost = best_cost.clone();
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      const int p = best_plane.at<int>(y, x);
      const float c = best_cost.at<float>(y, x);
      if (p <= 0 || p >= o.num_planes - 1 || c > o.max_cost) continue;
      if (std::sqrt(std::max(0.0f, ref_stats.var.at<float>(y, x))) < o.min_texture) continue;
      const float a = cost_before.at<float>(y, x), b = cost_after.at<float>(y, x);
      const float curvature = a - 2 * c + b;
      const double offset = curvature > 1e-6f ? std::clamp(0.5 * (a - b) / curvature, -0.5, 0.5) : 0;
      result.depth.at<float>(y, x) = static_cast<float>(1 / inverse_depth(p + offset));
    }
  }

  // Pass 2: refine along the smoothed first-pass surface (which follows slant and curvature
  // within the window): per-pixel depth offsets of a tenth of a plane, warped with remap.
  cv::Mat valid_mask = result.depth > 0;
  cv::Mat surface;
  {
    cv::Mat depth_sum, weight;
    cv::Mat w;
    valid_mask.convertTo(w, CV_32F, 1.0 / 255);
    cv::GaussianBlur(result.depth, depth_sum, cv::Size(0, 0), 2.0);
    cv::GaussianBlur(w, weight, cv::Size(0, 0), 2.0);
    cv::divide(depth_sum, cv::max(weight, 1e-6), surface);
    surface.setTo(0, valid_mask == 0);
  }
  const int steps = 9;  // offsets -4..4 tenths of... the plane spacing at each pixel
  cv::Mat refined_cost(size, CV_32F, cv::Scalar(1e9)), refined_depth = result.depth.clone();
  std::vector<cv::Mat> step_costs;
  for (int k = 0; k < steps; ++k) {
    const double step = (k - steps / 2) * 0.25;  // in planes
    cv::Mat depth_k(size, CV_32F);
    for (int y = 0; y < size.height; ++y) {
      for (int x = 0; x < size.width; ++x) {
        const float s = surface.at<float>(y, x);
        depth_k.at<float>(y, x) =
            s > 0 ? static_cast<float>(1 / (1 / s + step * (inv_near - inv_far) / (o.num_planes - 1)))
                  : static_cast<float>(range.max_depth);
      }
    }
    std::vector<cv::Mat> costs(sources.size());
    cv::parallel_for_(cv::Range(0, static_cast<int>(sources.size())), [&](const cv::Range& r) {
      for (int s = r.start; s < r.end; ++s) {
        const Image& src = model.images.at(sources[s]);
        cv::Mat mx, my, warped, valid;
        DepthWarpMaps(ref_cam, ref.cam_from_world, model.CameraOf(src), src.cam_from_world,
                      depth_k, &mx, &my);
        cv::remap(src_gray[s], warped, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
        cv::remap(ones, valid, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
        costs[s] = ZnccCost(ref_gray, ref_stats, warped, valid, o.window);
      }
    });
    step_costs.push_back(BestK(costs, o.best_k));
  }
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      const float s = surface.at<float>(y, x);
      if (s <= 0) continue;
      int best = -1;
      float bc = 1e9f;
      for (int k = 0; k < steps; ++k) {
        const float c = step_costs[k].at<float>(y, x);
        if (c < bc) bc = c, best = k;
      }
      if (best <= 0 || best >= steps - 1 || bc > o.max_cost) continue;
      const float a = step_costs[best - 1].at<float>(y, x), b = step_costs[best + 1].at<float>(y, x);
      const float curvature = a - 2 * bc + b;
      const double offset = curvature > 1e-7f ? std::clamp(0.5 * (a - b) / curvature, -0.5, 0.5) : 0;
      const double step = (best + offset - steps / 2) * 0.25;
      refined_depth.at<float>(y, x) =
          static_cast<float>(1 / (1 / s + step * (inv_near - inv_far) / (o.num_planes - 1)));
      refined_cost.at<float>(y, x) = bc;
    }
  }
  refined_depth.setTo(0, refined_cost > o.max_cost);
  result.depth = refined_depth;
  result.cost = refined_cost;
  return result;
}

cv::Mat FilterConsistent(const SparseModel& model, const std::map<int, cv::Mat>& depths,
                         int ref_image_id, const std::vector<int>& sources,
                         const ConsistencyOptions& o) {
  o.Check();
  const Image& ref = model.images.at(ref_image_id);
  const Camera& ref_cam = model.CameraOf(ref);
  const cv::Mat& depth = depths.at(ref_image_id);
  cv::Mat out = cv::Mat::zeros(depth.size(), CV_32F);
  const Eigen::Matrix3d kr = K(ref_cam), kr_inv = kr.inverse();
  struct Src {
    Eigen::Matrix3d k, k_inv, r;
    Eigen::Vector3d t;
    const cv::Mat* depth;
  };
  std::vector<Src> srcs;
  for (int s : sources) {
    auto it = depths.find(s);
    if (it == depths.end()) continue;
    const Image& image = model.images.at(s);
    const Rigid3d src_from_ref = image.cam_from_world * ref.cam_from_world.Inverse();
    const Eigen::Matrix3d ks = K(model.CameraOf(image));
    srcs.push_back({ks, ks.inverse(), src_from_ref.rotation.toRotationMatrix(),
                    src_from_ref.translation, &it->second});
  }
  cv::parallel_for_(cv::Range(0, depth.rows), [&](const cv::Range& range) {
    for (int y = range.start; y < range.end; ++y) {
      for (int x = 0; x < depth.cols; ++x) {
        const float d = depth.at<float>(y, x);
        if (d <= 0) continue;
        const Eigen::Vector3d pixel(x + 0.5, y + 0.5, 1);
        const Eigen::Vector3d point = d * (kr_inv * pixel);
        int consistent = 0;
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
        }
        if (consistent >= o.min_consistent) out.at<float>(y, x) = d;
      }
    }
  });
  return out;
}

cv::Mat NormalsFromDepth(const Camera& camera, const cv::Mat& depth) {
  const Eigen::Matrix3d k_inv = K(camera).inverse();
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
