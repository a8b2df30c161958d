#include "facemvs/mvs/patch_match.h"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <limits>
#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"
#include "patch_match_kernel.h"
#include "view_selection.h"

namespace facemvs {
namespace {

using mvs_internal::ToGrayFloat;

using internal::kPmLanes;
using internal::kPmMinVariance;
using internal::kPmNoMatch;
using internal::PmImage;
using internal::PmPatch;
using internal::PmRandom;
using internal::PmSourceGeometry;
using internal::PmWindow;

// A camera at one pyramid level in pixel-index coordinates (pixel centres at integers).
Eigen::Matrix3d IndexCalibration(const Camera& camera, const cv::Size& size) {
  const double sx = static_cast<double>(size.width) / camera.width;
  const double sy = static_cast<double>(size.height) / camera.height;
  Eigen::Matrix3d k = camera.CalibrationMatrix();
  k.row(0) *= sx;
  k.row(1) *= sy;
  k(0, 2) -= 0.5;
  k(1, 2) -= 0.5;
  return k;
}

PmImage View(const cv::Mat& m) {
  PmImage v;
  v.data = m.ptr<float>();
  v.width = m.cols;
  v.height = m.rows;
  v.stride = static_cast<int>(m.step1());
  return v;
}

// One source at one level: the homography terms and what the geometric term needs.
struct LevelSource {
  std::shared_ptr<const internal::PmQuadImage> image;
  PmSourceGeometry geometry;
  internal::PmBackProjection back;  // with the source's earlier depth map (geometric pass)
};

struct Hypothesis {
  float depth = 0;
  Eigen::Vector3f normal = Eigen::Vector3f(0, 0, -1);
};

// The per-pixel state of one level.
struct State {
  cv::Mat depth, normal, cost;  // CV_32F, CV_32FC3, CV_32F
  cv::Mat photometric_cost;     // CV_32F, the cost's photometric part (geometric pass only)
  Hypothesis At(int x, int y) const {
    const cv::Vec3f n = normal.at<cv::Vec3f>(y, x);
    return {depth.at<float>(y, x), Eigen::Vector3f(n[0], n[1], n[2])};
  }
  void Set(int x, int y, const Hypothesis& h, float c) {
    depth.at<float>(y, x) = h.depth;
    normal.at<cv::Vec3f>(y, x) = cv::Vec3f(h.normal.x(), h.normal.y(), h.normal.z());
    cost.at<float>(y, x) = c;
  }
};

// Calls f(xs, lanes) for the pixels of row y (of `cols`) that `active` holds (all where
// empty), of one checkerboard colour (-1: both), eight at a time.
template <typename F>
void ForActiveGroups(const cv::Mat& active, int cols, int y, int colour, F f) {
  int xs[kPmLanes];
  int lanes = 0;
  const uchar* a = active.empty() ? nullptr : active.ptr<uchar>(y);
  const int start = colour < 0 ? 0 : (y + colour) % 2, step = colour < 0 ? 1 : 2;
  for (int x = start; x < cols; x += step) {
    if (a && !a[x]) continue;
    xs[lanes++] = x;
    if (lanes == kPmLanes) {
      f(xs, lanes);
      lanes = 0;
    }
  }
  if (lanes > 0) f(xs, lanes);
}

class LevelSolver {
 public:
  LevelSolver(const cv::Mat& ref, const Eigen::Matrix3d& k_ref, std::vector<LevelSource> sources,
              const cv::Mat& active, const DepthRange& range, const PatchMatchOptions& o,
              uint32_t seed)
      : ref_(ref),
        ref_view_(View(ref)),
        sources_(std::move(sources)),
        active_(active),
        o_(o),
        window_(o.window_radius, o.window_step),
        seed_(seed) {
    k_inv_ = k_ref.inverse().cast<float>();
    inv_near_ = static_cast<float>(1 / range.min_depth);
    inv_far_ = static_cast<float>(1 / range.max_depth);
    min_depth_ = static_cast<float>(range.min_depth);
    max_depth_ = static_cast<float>(range.max_depth);
    best_k_ = std::max(1, std::min<int>(o.best_k, static_cast<int>(sources_.size())));
  }

  Eigen::Vector3f Ray(int x, int y) const { return k_inv_ * Eigen::Vector3f(x, y, 1); }

  Hypothesis Random(int x, int y, uint32_t k) const {
    Hypothesis h;
    const float u = PmRandom(seed_, x, y, k);
    h.depth = 1 / (inv_far_ + u * (inv_near_ - inv_far_));
    h.normal = RandomNormal(x, y, k + 1, 1.0f, -Ray(x, y).normalized());
    return h;
  }

  // A unit normal within 75 degrees of facing the camera (steeper planes are seen too
  // obliquely to match): `around` moved by up to `spread` in each coordinate.
  Eigen::Vector3f RandomNormal(int x, int y, uint32_t k, float spread,
                               const Eigen::Vector3f& around) const {
    const Eigen::Vector3f ray = Ray(x, y).normalized();
    Eigen::Vector3f n = around + spread * Eigen::Vector3f(2 * PmRandom(seed_, x, y, k) - 1,
                                                          2 * PmRandom(seed_, x, y, k + 1) - 1,
                                                          2 * PmRandom(seed_, x, y, k + 2) - 1);
    if (n.squaredNorm() < 1e-12f) n = -ray;
    n.normalize();
    constexpr float kMinFacing = 0.26f;  // cos 75 degrees
    const float facing = -n.dot(ray);
    if (facing < kMinFacing) {  // pull it back towards the camera
      n = (n + (kMinFacing - facing + 0.05f) * -ray).normalized();
      if (-n.dot(ray) < kMinFacing) n = -ray;
    }
    return n;
  }

  // The neighbour's plane at this pixel (Gipuma's plane propagation).
  bool Transfer(const Hypothesis& from, int fx, int fy, int x, int y, Hypothesis* out) const {
    const float denominator = from.normal.dot(Ray(x, y));
    if (!(denominator < -1e-6f)) return false;
    const float rho = from.depth * from.normal.dot(Ray(fx, fy));
    const float d = rho / denominator;
    if (!(d >= min_depth_ && d <= max_depth_)) return false;
    out->depth = d;
    out->normal = from.normal;
    return true;
  }

  // Aggregated costs of one hypothesis per lane of the patch; with `photometric`, also what
  // the photometric part alone aggregates to (the geometric pass judges max_cost on it).
  void Evaluate(const PmPatch& patch, const Hypothesis* h, const bool* use, float* cost,
                double* evaluations, float* photometric = nullptr) const {
    alignas(32) float m0[kPmLanes], m1[kPmLanes], m2[kPmLanes];
    std::array<std::array<float, kPmLanes>, 16> per_source, photometric_per_source;
    int active_lanes = 0;
    for (int l = 0; l < kPmLanes; ++l) {
      const bool on = l < patch.lanes && use[l];
      active_lanes += on;
      const Eigen::Vector3f ray = Ray(static_cast<int>(patch.x[l]), static_cast<int>(patch.y));
      const float rho = h[l].depth * h[l].normal.dot(ray);
      Eigen::Vector3f m = Eigen::Vector3f::Zero();
      if (on && std::abs(rho) > 1e-12f) m = k_inv_.transpose() * h[l].normal / rho;
      m0[l] = m.x(), m1[l] = m.y(), m2[l] = m.z();
    }
    if (active_lanes == 0) return;
    const int n = static_cast<int>(sources_.size());
    for (int s = 0; s < n; ++s) {
      const LevelSource& src = sources_[s];
      internal::EvaluatePatch(patch, window_, *src.image, src.geometry, m0, m1, m2,
                              per_source[s].data());
      if (photometric) photometric_per_source[s] = per_source[s];
      if (src.back.depth) {
        float depth[kPmLanes], error[kPmLanes];
        for (int l = 0; l < kPmLanes; ++l) depth[l] = h[l].depth;
        internal::ForwardBackwardErrors(src.geometry, src.back, patch.x, patch.y, depth,
                                        static_cast<float>(o_.geometric_max_px), error);
        for (int l = 0; l < patch.lanes; ++l) {
          if (use[l]) per_source[s][l] += static_cast<float>(o_.geometric_weight) * error[l];
        }
      }
    }
    *evaluations += static_cast<double>(active_lanes) * n;
    // Each lane's mean of its best_k_ smallest costs, summed in ascending order: a sorted
    // list per lane kept by compare-exchange, all lanes at once and without branches.
    const auto best_k_mean = [&](const std::array<std::array<float, kPmLanes>, 16>& costs,
                                 float* out) {
      std::array<std::array<float, kPmLanes>, 16> sorted;
      for (int q = 0; q < best_k_; ++q) sorted[q].fill(std::numeric_limits<float>::infinity());
      for (int s = 0; s < n; ++s) {
        std::array<float, kPmLanes> v = costs[s];
        for (int q = 0; q < best_k_; ++q) {
          for (int l = 0; l < kPmLanes; ++l) {
            const float low = std::min(sorted[q][l], v[l]);
            v[l] = std::max(sorted[q][l], v[l]);
            sorted[q][l] = low;
          }
        }
      }
      for (int l = 0; l < kPmLanes; ++l) {
        float sum = 0;
        for (int q = 0; q < best_k_; ++q) sum += sorted[q][l];
        out[l] = sum / best_k_;
      }
    };
    float mean[kPmLanes], photometric_mean[kPmLanes];
    best_k_mean(per_source, mean);
    if (photometric) best_k_mean(photometric_per_source, photometric_mean);
    for (int l = 0; l < patch.lanes; ++l) {
      if (!use[l]) continue;
      cost[l] = mean[l];
      if (photometric) photometric[l] = photometric_mean[l];
    }
  }

  // Costs of the current hypotheses of every active pixel.
  void Score(State* state, double* evaluations) const {
    std::vector<double> evals(ref_.rows, 0.0);
    cv::parallel_for_(cv::Range(0, ref_.rows), [&](const cv::Range& range) {
      for (int y = range.start; y < range.end; ++y) {
        ForGroups(y, -1, [&](const int* xs, int lanes) {
          PmPatch patch;
          internal::BuildPatch(ref_view_, window_, static_cast<float>(o_.sigma_color), y, xs, lanes,
                               &patch);
          Hypothesis h[kPmLanes];
          bool use[kPmLanes] = {};
          float cost[kPmLanes], photometric[kPmLanes];
          const bool split = !state->photometric_cost.empty();
          for (int l = 0; l < lanes; ++l) h[l] = state->At(xs[l], y), use[l] = true;
          for (int l = lanes; l < kPmLanes; ++l) h[l] = h[0];
          Evaluate(patch, h, use, cost, &evals[y], split ? photometric : nullptr);
          for (int l = 0; l < lanes; ++l) {
            state->cost.at<float>(y, xs[l]) = cost[l];
            if (split) state->photometric_cost.at<float>(y, xs[l]) = photometric[l];
          }
        });
      }
    });
    for (double e : evals) *evaluations += e;
  }

  // One red-black sweep: propagation from the other colour, then random refinement (with
  // `fresh_guess`, a random plane among its hypotheses).
  void Sweep(State* state, int iteration, float depth_spread, float normal_spread,
             bool fresh_guess, double* evaluations) const {
    for (int colour = 0; colour < 2; ++colour) {
      std::vector<double> evals(ref_.rows, 0.0);
      cv::parallel_for_(cv::Range(0, ref_.rows), [&](const cv::Range& range) {
        for (int y = range.start; y < range.end; ++y) {
          ForGroups(y, colour, [&](const int* xs, int lanes) {
            UpdateGroup(state, y, xs, lanes, iteration, depth_spread, normal_spread, fresh_guess,
                        &evals[y]);
          });
        }
      });
      for (double e : evals) *evaluations += e;
    }
  }

 private:
  template <typename F>
  void ForGroups(int y, int colour, F f) const {
    ForActiveGroups(active_, ref_.cols, y, colour, f);
  }

  bool Active(int x, int y) const {
    return x >= 0 && y >= 0 && x < ref_.cols && y < ref_.rows &&
           (active_.empty() || active_.at<uchar>(y, x));
  }

  void UpdateGroup(State* state, int y, const int* xs, int lanes, int iteration,
                   float depth_spread, float normal_spread, bool fresh_guess,
                   double* evaluations) const {
    PmPatch patch;
    internal::BuildPatch(ref_view_, window_, static_cast<float>(o_.sigma_color), y, xs, lanes,
                         &patch);
    Hypothesis best[kPmLanes];
    float best_cost[kPmLanes];
    for (int l = 0; l < lanes; ++l) {
      best[l] = state->At(xs[l], y);
      best_cost[l] = state->cost.at<float>(y, xs[l]);
    }
    for (int l = lanes; l < kPmLanes; ++l) best[l] = best[0], best_cost[l] = kPmNoMatch;
    const bool split = !state->photometric_cost.empty();
    float best_photometric[kPmLanes] = {};
    for (int l = 0; split && l < lanes; ++l) {
      best_photometric[l] = state->photometric_cost.at<float>(y, xs[l]);
    }
    const auto consider = [&](const Hypothesis* h, const bool* use) {
      float cost[kPmLanes], photometric[kPmLanes];
      Evaluate(patch, h, use, cost, evaluations, split ? photometric : nullptr);
      for (int l = 0; l < lanes; ++l) {
        if (use[l] && cost[l] < best_cost[l]) {
          best[l] = h[l], best_cost[l] = cost[l];
          if (split) best_photometric[l] = photometric[l];
        }
      }
    };
    // Propagation: the four neighbours, then in each direction the best of the pixels of the
    // other colour 3 to 11 steps away (ACMH's far candidates, Xu & Tao, CVPR 2019).
    static constexpr int kDirs[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
    for (int far = 0; far < 2; ++far) {
      for (int d = 0; d < 4; ++d) {
        // Above the coarsest level the planes start from a converged search: fewer far
        // candidates (see PatchMatchOptions::fine_far_directions).
        if (far && !fresh_guess &&
            (o_.fine_far_directions == 0 ||
             (o_.fine_far_directions == 2 && d / 2 != (iteration & 1)))) {
          continue;
        }
        const int* dir = kDirs[d];
        Hypothesis h[kPmLanes];
        bool use[kPmLanes] = {};
        bool any = false;
        for (int l = 0; l < lanes; ++l) {
          int bx = -1, by = -1;
          if (!far) {
            bx = xs[l] + dir[0], by = y + dir[1];
            if (!Active(bx, by)) continue;
          } else {
            float c = kPmNoMatch + 1;
            for (int step = 3; step <= 11; step += 2) {
              const int px = xs[l] + dir[0] * step, py = y + dir[1] * step;
              if (!Active(px, py)) break;
              const float pc = state->cost.at<float>(py, px);
              if (pc < c) c = pc, bx = px, by = py;
            }
            if (bx < 0) continue;
          }
          use[l] = Transfer(state->At(bx, by), bx, by, xs[l], y, &h[l]);
          any |= use[l];
        }
        for (int l = 0; l < kPmLanes; ++l) {
          if (!use[l]) h[l] = best[l < lanes ? l : 0];
        }
        if (any) consider(h, use);
      }
    }
    // Refinement around the best: both perturbed, each alone, and (fresh_guess) a random plane.
    const uint32_t base = 1000u * static_cast<uint32_t>(iteration + 1);
    for (int kind = 0; kind < (fresh_guess ? 4 : 3); ++kind) {
      Hypothesis h[kPmLanes];
      bool use[kPmLanes] = {};
      for (int l = 0; l < lanes; ++l) {
        const int x = xs[l];
        const uint32_t k = base + 10u * kind;
        if (kind == 3) {
          h[l] = Random(x, y, k);
        } else {
          h[l] = best[l];
          if (kind != 2) {
            const float f = 1 + depth_spread * (2 * PmRandom(seed_, x, y, k) - 1);
            h[l].depth = std::clamp(best[l].depth * f, min_depth_, max_depth_);
          }
          if (kind != 1) h[l].normal = RandomNormal(x, y, k + 1, normal_spread, best[l].normal);
        }
        use[l] = true;
      }
      for (int l = lanes; l < kPmLanes; ++l) h[l] = h[0];
      consider(h, use);
    }
    for (int l = 0; l < lanes; ++l) {
      state->Set(xs[l], y, best[l], best_cost[l]);
      if (split) state->photometric_cost.at<float>(y, xs[l]) = best_photometric[l];
    }
  }

  const cv::Mat& ref_;
  PmImage ref_view_;
  std::vector<LevelSource> sources_;
  cv::Mat active_;
  const PatchMatchOptions& o_;
  PmWindow window_;
  uint32_t seed_;
  Eigen::Matrix3f k_inv_;
  float inv_near_, inv_far_, min_depth_, max_depth_;
  int best_k_ = 1;
};

// The pixels of `active` (all where empty) whose own patch has texture. The others score
// kPmNoMatch under every plane (a flat background, a clipped highlight), so sweeping
// hypotheses over them costs time and cannot give a depth.
cv::Mat TexturedPixels(const cv::Mat& image, const cv::Mat& active, const PatchMatchOptions& o) {
  const PmImage view = View(image);
  const PmWindow window(o.window_radius, o.window_step);
  cv::Mat textured(image.size(), CV_8U, cv::Scalar(0));
  cv::parallel_for_(cv::Range(0, image.rows), [&](const cv::Range& range) {
    PmPatch patch;
    for (int y = range.start; y < range.end; ++y) {
      uchar* t = textured.ptr<uchar>(y);
      ForActiveGroups(active, image.cols, y, -1, [&](const int* xs, int lanes) {
        internal::BuildPatch(view, window, static_cast<float>(o.sigma_color), y, xs, lanes, &patch);
        for (int l = 0; l < lanes; ++l) t[xs[l]] = patch.var_r[l] > kPmMinVariance ? 255 : 0;
      });
    }
  });
  return textured;
}

}  // namespace

void PatchMatchOptions::Check() const {
  if (window_radius < 1 || window_radius > 10 || window_step < 1 || window_step > window_radius ||
      (2 * (window_radius / window_step) + 1) * (2 * (window_radius / window_step) + 1) >
          internal::kPmMaxSamples) {
    ThrowError("--window-radius must be 1 to 10 with a step of 1 to the radius (at most 121 ",
               "samples).");
  }
  if (!(sigma_color > 0)) ThrowError("--sigma-color must be positive.");
  for (const auto& [directions, flag] : {std::pair{fine_far_directions, "--far-directions"},
                                         std::pair{geometric_far_directions,
                                                   "--geometric-far-directions"}}) {
    if (directions != 0 && directions != 2 && directions != 4) {
      ThrowError(flag, " must be 0, 2 or 4.");
    }
  }
  if (num_sources < 1 || num_sources > 16 || best_k < 1) {
    ThrowError("--views must be 1 to 16 and best-k at least 1.");
  }
  if (!(min_angle_deg >= 0 && max_angle_deg > min_angle_deg)) {
    ThrowError("The triangulation angle range must be increasing.");
  }
  if (levels < 1 || levels > 6 || coarse_iterations < 1 || fine_iterations < 0 ||
      resumed_iterations < 0 || geometric_iterations < 0) {
    ThrowError("PatchMatch needs 1 to 6 levels and at least one iteration at the coarsest.");
  }
  if (!(geometric_weight >= 0) || !(geometric_max_px > 0) || !(max_cost > 0)) {
    ThrowError("PatchMatch cost limits must be positive.");
  }
}

std::vector<int> SelectPatchMatchSources(const SparseModel& model, int ref_image_id,
                                         double scene_depth, const PatchMatchOptions& o) {
  const Image& ref = model.images.at(ref_image_id);
  const Eigen::Vector3d center = ref.ProjectionCenter();
  const Eigen::Vector3d target = center + scene_depth * ref.ViewingDirection();
  std::vector<std::pair<double, int>> candidates;
  for (const auto& [id, image] : model.images) {
    if (id == ref_image_id) continue;
    const Eigen::Vector3d p = image.cam_from_world * target;
    if (p.z() <= 0) continue;
    const Camera& camera = model.CameraOf(image);
    const Eigen::Vector2d px = camera.Project(p);
    if (px.x() < 0 || px.y() < 0 || px.x() > camera.width || px.y() > camera.height) continue;
    const Eigen::Vector3d a = (center - target).normalized();
    const Eigen::Vector3d b = (image.ProjectionCenter() - target).normalized();
    const double angle = std::acos(std::clamp(a.dot(b), -1.0, 1.0)) * 180 / M_PI;
    if (angle < o.min_angle_deg || angle > o.max_angle_deg) continue;
    candidates.emplace_back(std::abs(angle - 15.0), id);
  }
  return mvs_internal::BestCandidates(std::move(candidates), o.num_sources);
}

PatchMatchResult ComputePatchMatchDepth(const SparseModel& model,
                                        const std::map<int, cv::Mat>& images, int ref_image_id,
                                        const std::vector<int>& sources, const DepthRange& range,
                                        const PatchMatchOptions& o, const cv::Mat& mask,
                                        const std::map<int, cv::Mat>* source_depths,
                                        const PatchMatchResult* init) {
  o.Check();
  if (sources.empty()) ThrowError("A depth map needs at least one source view.");
  if (!(range.min_depth > 0 && range.max_depth > range.min_depth)) {
    ThrowError("The depth range [", range.min_depth, ", ", range.max_depth, "] is invalid.");
  }
  const bool geometric = source_depths != nullptr && init != nullptr;
  const bool from_coarse = !geometric && init != nullptr && !init->raw_depth.empty();
  const Image& ref = model.images.at(ref_image_id);
  const Camera& ref_camera = model.CameraOf(ref);
  const int levels = geometric ? 1 : o.levels;
  // Pyramids of the reference and the sources, an image per core (here and for the sources'
  // quad images below: a second of one core on the shared scan's 48 passes otherwise).
  std::vector<int> pyramid_ids = {ref_image_id};
  pyramid_ids.insert(pyramid_ids.end(), sources.begin(), sources.end());
  for (int id : pyramid_ids) FACEMVS_CHECK(images.count(id) && !images.at(id).empty());
  std::vector<std::vector<cv::Mat>> pyramid(pyramid_ids.size());
  cv::parallel_for_(cv::Range(0, static_cast<int>(pyramid.size())), [&](const cv::Range& r) {
    for (int i = r.start; i < r.end; ++i) {
      pyramid[i].push_back(ToGrayFloat(images.at(pyramid_ids[i])));
      for (int l = 1; l < levels; ++l) {
        cv::Mat down;
        cv::pyrDown(pyramid[i].back(), down);
        pyramid[i].push_back(down);
      }
    }
  });
  FACEMVS_CHECK(mask.empty() || mask.size() == pyramid[0][0].size());
  PatchMatchResult result;
  State state;
  int top = levels - 1;
  if (from_coarse) {
    // Levels no larger than the earlier result add nothing to it: start above them.
    FACEMVS_CHECK(init->raw_normal.size() == init->raw_depth.size());
    while (top > 0 && pyramid[0][top].cols <= init->raw_depth.cols) --top;
    state.depth = init->raw_depth;
    state.normal = init->raw_normal;
  }
  for (int level = top; level >= 0; --level) {
    const cv::Mat& ref_image = pyramid[0][level];
    const cv::Size size = ref_image.size();
    const Eigen::Matrix3d k_ref = IndexCalibration(ref_camera, size);
    std::vector<LevelSource> level_sources(sources.size());
    cv::parallel_for_(cv::Range(0, static_cast<int>(sources.size())), [&](const cv::Range& rs) {
      for (int s = rs.start; s < rs.end; ++s) {
        const Image& src = model.images.at(sources[s]);
        const cv::Mat& src_image = pyramid[s + 1][level];
        const Eigen::Matrix3d k_src = IndexCalibration(model.CameraOf(src), src_image.size());
        const Rigid3d src_from_ref = src.cam_from_world * ref.cam_from_world.Inverse();
        const Eigen::Matrix3d r = src_from_ref.rotation.toRotationMatrix();
        const Eigen::Matrix3d a = k_src * r * k_ref.inverse();
        const Eigen::Vector3d b = k_src * src_from_ref.translation;
        LevelSource ls;
        ls.image = std::make_shared<internal::PmQuadImage>(View(src_image));
        for (int i = 0; i < 9; ++i) ls.geometry.a[i] = static_cast<float>(a(i / 3, i % 3));
        for (int i = 0; i < 3; ++i) ls.geometry.b[i] = static_cast<float>(b(i));
        if (geometric) {
          const auto it = source_depths->find(sources[s]);
          if (it != source_depths->end() && it->second.size() == src_image.size()) {
            FACEMVS_CHECK(it->second.type() == CV_32F);
            const Eigen::Matrix3d m = k_ref * r.transpose() * k_src.inverse();
            const Eigen::Vector3d c = k_ref * r.transpose() * src_from_ref.translation;
            for (int i = 0; i < 9; ++i) ls.back.m[i] = static_cast<float>(m(i / 3, i % 3));
            for (int i = 0; i < 3; ++i) ls.back.c[i] = static_cast<float>(c(i));
            ls.back.depth = it->second.ptr<float>();
            ls.back.width = it->second.cols, ls.back.height = it->second.rows;
            ls.back.stride = static_cast<int>(it->second.step1());
          }
        }
        level_sources[s] = ls;
      }
    });
    cv::Mat active;
    if (!mask.empty()) {
      cv::Mat m;
      cv::resize(mask, m, size, 0, 0, cv::INTER_AREA);
      active = m > 0;
    }
    active = TexturedPixels(ref_image, active, o);
    const uint32_t seed = o.seed * 7919u + static_cast<uint32_t>(ref_image_id) * 131u +
                          static_cast<uint32_t>(level) * 17u + (geometric ? 1000003u : 0u);
    // The geometric pass's sweep has its own far candidates.
    PatchMatchOptions level_o = o;
    if (geometric) level_o.fine_far_directions = o.geometric_far_directions;
    const LevelSolver solver(ref_image, k_ref, level_sources, active, range, level_o, seed);
    // Start: random at the coarsest level, the coarser level's planes above it, or `init`.
    State next;
    next.depth = cv::Mat(size, CV_32F, cv::Scalar(0));
    next.normal = cv::Mat(size, CV_32FC3, cv::Scalar::all(0));
    next.cost = cv::Mat(size, CV_32F, cv::Scalar(kPmNoMatch));
    Eigen::Matrix3f k_coarse_inv = Eigen::Matrix3f::Identity();
    float to_coarse_x = 0, to_coarse_y = 0;
    if (!state.depth.empty()) {
      k_coarse_inv = IndexCalibration(ref_camera, state.depth.size()).inverse().cast<float>();
      to_coarse_x = static_cast<float>(state.depth.cols) / size.width;
      to_coarse_y = static_cast<float>(state.depth.rows) / size.height;
    }
    // Rows on every core: each pixel's start depends on its own position only.
    cv::parallel_for_(cv::Range(0, size.height), [&](const cv::Range& rows) {
      for (int y = rows.start; y < rows.end; ++y) {
        for (int x = 0; x < size.width; ++x) {
          Hypothesis h;
          bool set = false;
          if (geometric && init->raw_depth.at<float>(y, x) > 0) {
            const cv::Vec3f n = init->raw_normal.at<cv::Vec3f>(y, x);
            h.depth = init->raw_depth.at<float>(y, x);
            h.normal = Eigen::Vector3f(n[0], n[1], n[2]);
            set = true;
          } else if (!state.depth.empty()) {
            // x / 2 between pyramid levels (pyrDown centres coarse pixel i on fine pixel 2i);
            // from an earlier result, the coarse pixel whose area holds this pixel's centre.
            const bool from_init = from_coarse && level == top;
            const int cx = std::min(from_init ? static_cast<int>((x + 0.5f) * to_coarse_x) : x / 2,
                                    state.depth.cols - 1);
            const int cy = std::min(from_init ? static_cast<int>((y + 0.5f) * to_coarse_y) : y / 2,
                                    state.depth.rows - 1);
            const Hypothesis c = state.At(cx, cy);
            const Eigen::Vector3f coarse_ray = k_coarse_inv * Eigen::Vector3f(cx, cy, 1);
            const float rho = c.depth * c.normal.dot(coarse_ray);
            const float denominator = c.normal.dot(solver.Ray(x, y));
            if (c.depth > 0 && denominator < -1e-6f) {
              h.depth = std::clamp(rho / denominator, static_cast<float>(range.min_depth),
                                   static_cast<float>(range.max_depth));
              h.normal = c.normal;
              set = true;
            }
          }
          if (!set) h = solver.Random(x, y, 1);
          next.Set(x, y, h, kPmNoMatch);
        }
      }
    });
    // The geometric pass keeps each plane's photometric cost too, for max_cost to judge
    // (instead of scoring the kept planes again without the geometric term).
    const bool photometric_limit = geometric && o.geometric_photometric_limit;
    if (photometric_limit) next.photometric_cost = cv::Mat(size, CV_32F, cv::Scalar(kPmNoMatch));
    state = next;
    solver.Score(&state, &result.evaluations);
    const bool coarsest = level == levels - 1 && !geometric && !from_coarse;
    const bool resumed = from_coarse && level == top;
    const int iterations = geometric   ? o.geometric_iterations
                           : coarsest  ? o.coarse_iterations
                           : resumed   ? o.resumed_iterations
                                       : o.fine_iterations;
    for (int it = 0; it < iterations; ++it) {
      const float scale = std::pow(0.5f, static_cast<float>(it));
      const float depth_spread = (coarsest ? 0.05f : 0.01f) * scale;
      const float normal_spread = (coarsest ? 0.5f : 0.15f) * scale;
      // A random plane wins where the planes are still random; on planes carried up from a
      // coarser level, one such guess per sweep cost a twelfth of the time and no accuracy
      // (shared scan: fused accuracy median 0.068 -> 0.067 mm).
      solver.Sweep(&state, it, depth_spread, normal_spread, coarsest, &result.evaluations);
    }
    if (level == 0) {
      result.raw_depth = state.depth.clone();
      result.raw_normal = state.normal.clone();
      if (photometric_limit) state.cost = state.photometric_cost;
      result.cost = state.cost.clone();
      result.depth = state.depth.clone();
      result.normal = state.normal.clone();
      const cv::Mat rejected = state.cost > o.max_cost;
      result.depth.setTo(0, rejected);
      result.normal.setTo(cv::Scalar::all(0), rejected);
      if (!active.empty()) {
        result.depth.setTo(0, active == 0);
        result.normal.setTo(cv::Scalar::all(0), active == 0);
        result.raw_depth.setTo(0, active == 0);
      }
    }
  }
  return result;
}

}  // namespace facemvs
