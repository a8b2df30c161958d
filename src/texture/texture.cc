#include "facemvs/texture/texture.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/gltf_io.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/undistort.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/progress.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/render/ray_caster.h"

namespace facemvs {
namespace {

constexpr int kMaxViewsPerFace = 8;

struct ViewData {
  Eigen::Matrix3f rotation;
  Eigen::Vector3f translation, center;
  float fx, fy, cx, cy;
  int width, height;
  bool distorted;
  cv::Mat border;  // CV_32F weight in [0, 1]: distance to the mask or image border, faded
};

struct Candidate {
  int view = -1;
  float score = 0;
};
using Candidates = std::array<Candidate, kMaxViewsPerFace>;

Eigen::Vector3f Bilinear(const cv::Mat& image, float x, float y) {
  // x, y in pixels with COLMAP's convention (the top-left pixel's centre at 0.5).
  x -= 0.5f, y -= 0.5f;
  const int x0 = std::clamp(static_cast<int>(std::floor(x)), 0, image.cols - 1);
  const int y0 = std::clamp(static_cast<int>(std::floor(y)), 0, image.rows - 1);
  const int x1 = std::min(x0 + 1, image.cols - 1), y1 = std::min(y0 + 1, image.rows - 1);
  const float ax = std::clamp(x - x0, 0.0f, 1.0f), ay = std::clamp(y - y0, 0.0f, 1.0f);
  const auto at = [&](int r, int c) -> Eigen::Vector3f {
    if (image.type() == CV_8UC3) {
      const cv::Vec3b& v = image.at<cv::Vec3b>(r, c);
      return Eigen::Vector3f(v[0], v[1], v[2]) * (1.0f / 255);
    }
    const cv::Vec3f& v = image.at<cv::Vec3f>(r, c);
    return Eigen::Vector3f(v[0], v[1], v[2]);
  };
  return (1 - ay) * ((1 - ax) * at(y0, x0) + ax * at(y0, x1)) +
         ay * ((1 - ax) * at(y1, x0) + ax * at(y1, x1));
}

class ViewSampler {
 public:
  ViewSampler(const std::vector<TextureView>& views, const TriangleMesh& mesh,
              const TextureOptions& o)
      : views_(views), caster_(mesh), o_(o) {
    for (const auto& v : views) {
      ViewData d;
      d.rotation = v.cam_from_world.rotation.toRotationMatrix().cast<float>();
      d.translation = v.cam_from_world.translation.cast<float>();
      d.center = v.cam_from_world.Inverse().translation.cast<float>();
      const Intrinsics k = v.camera.GetIntrinsics();
      d.fx = static_cast<float>(k.fx), d.fy = static_cast<float>(k.fy);
      d.cx = static_cast<float>(k.cx), d.cy = static_cast<float>(k.cy);
      d.width = v.camera.width, d.height = v.camera.height;
      d.distorted = v.camera.HasDistortion();
      cv::Mat inside(d.height, d.width, CV_8U, cv::Scalar(255));
      if (!v.mask.empty()) inside = v.mask > 127;
      cv::rectangle(inside, cv::Rect(0, 0, d.width, d.height), cv::Scalar(0), 1);
      cv::Mat dist;
      cv::distanceTransform(inside, dist, cv::DIST_L2, 3);
      d.border = cv::min(dist / static_cast<float>(o.border_pixels), 1.0f);
      data_.push_back(std::move(d));
    }
  }

  // Weight of view `v` for surface point p with normal n, 0 when it does not see it; the
  // pixel is returned in (x, y).
  float Weight(int v, const Eigen::Vector3f& p, const Eigen::Vector3f& n, float* x, float* y,
               bool test_occlusion) const {
    const ViewData& d = data_[v];
    const Eigen::Vector3f pc = d.rotation * p + d.translation;
    if (pc.z() <= 0) return 0;
    if (d.distorted) {
      const Eigen::Vector2d px = views_[v].camera.Project(pc.cast<double>());
      *x = static_cast<float>(px.x()), *y = static_cast<float>(px.y());
    } else {
      *x = d.fx * pc.x() / pc.z() + d.cx;
      *y = d.fy * pc.y() / pc.z() + d.cy;
    }
    if (!(*x >= 1 && *y >= 1 && *x < d.width - 1 && *y < d.height - 1)) return 0;
    const Eigen::Vector3f to_cam = d.center - p;
    const float dist = to_cam.norm();
    const float cos = n.dot(to_cam) / dist;
    if (cos < o_.min_cos) return 0;
    const float border = d.border.at<float>(static_cast<int>(*y), static_cast<int>(*x));
    if (border <= 0) return 0;
    if (test_occlusion) {
      // Start a little off the surface so the ray does not hit its own triangle.
      const Eigen::Vector3f origin = p + 2e-4f * n;
      if (caster_.Occluded(origin, d.center - origin, 1e-4f, 0.999f)) return 0;
    }
    const float resolution = d.fx / pc.z();
    return cos * cos * resolution * resolution * border;
  }

  float PixelsPerMetre(int v, const Eigen::Vector3f& p) const {
    const ViewData& d = data_[v];
    return d.fx / (d.rotation * p + d.translation).z();
  }

 private:
  const std::vector<TextureView>& views_;
  RayCaster caster_;
  TextureOptions o_;
  std::vector<ViewData> data_;
};

Eigen::Vector3f FaceNormal(const TriangleMesh& m, int f) {
  const auto& a = m.vertices[m.faces[f][0]];
  return (m.vertices[m.faces[f][1]] - a).cross(m.vertices[m.faces[f][2]] - a).normalized();
}

// Colour of a small patch around (x, y): a few taps, so that a pixel of misregistration or
// sensor noise does not decide a view's gain.
Eigen::Vector3f PatchMean(const cv::Mat& image, float x, float y) {
  constexpr float r = 1.5f;
  return (Bilinear(image, x, y) + Bilinear(image, x - r, y) + Bilinear(image, x + r, y) +
          Bilinear(image, x, y - r) + Bilinear(image, x, y + r)) *
         0.2f;
}

struct ColorLevels {
  std::vector<Eigen::Vector3f> gains;
  float vignetting[3] = {0, 0, 0};  // per channel: k of the log falloff k r^2
  double residual_median = 0;       // |log ratio| between views after levelling, first channel

  // The levelled colour of `color`, seen by view v at pixel (x, y).
  Eigen::Vector3f Apply(const std::vector<TextureView>& views, int v, float x, float y,
                        const Eigen::Vector3f& color) const;
};

// Squared distance of a pixel from the image centre, over the squared half diagonal.
float RadiusSquared(const TextureView& view, float x, float y) {
  const float hx = 0.5f * view.camera.width, hy = 0.5f * view.camera.height;
  return ((x - hx) * (x - hx) + (y - hy) * (y - hy)) / (hx * hx + hy * hy);
}

// Per-view, per-channel gains (real cameras re-expose every photo: the Buddha set's differ by
// up to 2x) and the lens's vignetting, a log falloff k r^2 shared by all views (the Buddha
// set's corners are about a fifth darker than its centre; one term, because a subject in the
// middle of the frame says little about the corners and a second one runs wild there): least
// squares on log colour ratios between every pair of views that see a sampled surface point
// unoccluded (not only the views blended there, so a view's gain ties it to all its
// neighbours), robust to highlights and misregistration (Huber, reweighted), gains pulled
// weakly towards 1.
ColorLevels LevelColors(const TriangleMesh& mesh, const std::vector<TextureView>& views,
                        const ViewSampler& sampler, bool vignetting) {
  const int n = static_cast<int>(views.size());
  ColorLevels levels;
  levels.gains.assign(n, Eigen::Vector3f::Ones());
  const int64_t nf = static_cast<int64_t>(mesh.faces.size());
  const int64_t stride = std::max<int64_t>(1, nf / 20000);
  struct Pair {
    int a, b;
    Eigen::Vector3f r;  // log(colour in b) - log(colour in a)
    float r2_a, r2_b;   // squared radii of the two pixels
  };
  std::vector<std::vector<Pair>> per_face((nf + stride - 1) / stride);
#pragma omp parallel for schedule(dynamic, 64)
  for (int64_t s = 0; s < static_cast<int64_t>(per_face.size()); ++s) {
    const int64_t f = s * stride;
    const Eigen::Vector3f p = (mesh.vertices[mesh.faces[f][0]] + mesh.vertices[mesh.faces[f][1]] +
                               mesh.vertices[mesh.faces[f][2]]) / 3.0f;
    const Eigen::Vector3f normal = FaceNormal(mesh, static_cast<int>(f));
    struct Seen {
      int view;
      Eigen::Vector3f log_color;
      float r2;
    };
    std::vector<Seen> seen;
    for (int v = 0; v < n; ++v) {
      float x, y;
      if (sampler.Weight(v, p, normal, &x, &y, true) <= 0) continue;
      const Eigen::Vector3f col = PatchMean(views[v].image, x, y);
      // Too dark for a ratio, or clipped (a saturated highlight says nothing of the gain).
      if (col.minCoeff() < 0.02f || col.maxCoeff() > 0.98f) continue;
      seen.push_back({v, col.array().log().matrix(), RadiusSquared(views[v], x, y)});
    }
    for (size_t i = 0; i < seen.size(); ++i) {
      for (size_t j = i + 1; j < seen.size(); ++j) {
        const Seen &a = seen[i], &b = seen[j];
        per_face[s].push_back({a.view, b.view, b.log_color - a.log_color, a.r2, b.r2});
      }
    }
  }
  std::vector<Pair> pairs;
  for (auto& v : per_face) pairs.insert(pairs.end(), v.begin(), v.end());
  if (pairs.empty()) return levels;
  // Unknowns: log gain per view, then k. The pair's ratio is predicted as
  // x_a - x_b - k (r2_a - r2_b): both views' colours, levelled, agree.
  const int terms = vignetting ? 1 : 0;
  const int m = n + terms;
  constexpr double kHuber = 0.05;  // log units: 5 % of brightness
  const double lambda = 1e-2 * static_cast<double>(pairs.size()) / n + 1e-6;
  std::vector<double> residuals;
  for (int c = 0; c < 3; ++c) {
    Eigen::VectorXd x = Eigen::VectorXd::Zero(m);
    for (int iteration = 0; iteration < 4; ++iteration) {
      Eigen::MatrixXd ata = Eigen::MatrixXd::Zero(m, m);
      ata.topLeftCorner(n, n).diagonal().setConstant(lambda);
      for (int t = n; t < m; ++t) ata(t, t) = 1e-6 * static_cast<double>(pairs.size());
      Eigen::VectorXd atb = Eigen::VectorXd::Zero(m);
      for (const Pair& q : pairs) {
        // The row holds at most three entries: the two gains and the vignetting term.
        const int idx[3] = {q.a, q.b, n};
        const double coef[3] = {1, -1, -(q.r2_a - q.r2_b)};
        const int k = 2 + terms;
        double predicted = 0;
        for (int i = 0; i < k; ++i) predicted += coef[i] * x[idx[i]];
        const double e = std::abs(q.r[c] - predicted);
        const double w = iteration == 0 || e <= kHuber ? 1.0 : kHuber / e;
        for (int i = 0; i < k; ++i) {
          for (int j = 0; j < k; ++j) ata(idx[i], idx[j]) += w * coef[i] * coef[j];
          atb(idx[i]) += w * coef[i] * q.r[c];
        }
        if (iteration == 3 && c == 0) residuals.push_back(e);
      }
      x = ata.ldlt().solve(atb);
    }
    for (int v = 0; v < n; ++v)
      levels.gains[v][c] = std::clamp(std::exp(static_cast<float>(x[v])), 0.5f, 2.0f);
    if (terms) levels.vignetting[c] = static_cast<float>(x[n]);
  }
  std::nth_element(residuals.begin(), residuals.begin() + residuals.size() / 2, residuals.end());
  levels.residual_median = residuals[residuals.size() / 2];
  return levels;
}

Eigen::Vector3f ColorLevels::Apply(const std::vector<TextureView>& views, int v, float x, float y,
                                   const Eigen::Vector3f& color) const {
  const float r2 = RadiusSquared(views[v], x, y);
  Eigen::Vector3f out = color.cwiseProduct(gains[v]);
  for (int c = 0; c < 3; ++c) out[c] *= std::exp(-vignetting[c] * r2);
  return out;
}

// "+24%": the brightening a correction factor applies.
std::string FormatPercent(double factor) {
  const long percent = std::lround(100 * (factor - 1));
  return (percent >= 0 ? "+" : "") + std::to_string(percent) + "%";
}

// Fills texels outside the covered set from their covered neighbours, ring by ring: each ring
// gives an empty texel next to a covered one the mean of its covered 3x3 neighbours. Only the
// front is visited (an atlas of 5376^2 texels would otherwise be swept and copied whole per ring).
void Dilate(cv::Mat* color, cv::Mat* valid, int rings) {
  const int rows = valid->rows, cols = valid->cols;
  constexpr uint8_t kQueued = 1;  // empty, already on the next ring's front
  std::vector<int> front;
  const auto enqueue_neighbours = [&](int y, int x, std::vector<int>* out) {
    for (int dy = -1; dy <= 1; ++dy) {
      const int yy = y + dy;
      if (yy < 0 || yy >= rows) continue;
      uint8_t* vr = valid->ptr<uint8_t>(yy);
      for (int dx = -1; dx <= 1; ++dx) {
        const int xx = x + dx;
        if (xx < 0 || xx >= cols || vr[xx] != 0) continue;
        vr[xx] = kQueued;
        out->push_back(yy * cols + xx);
      }
    }
  };
  for (int y = 0; y < rows; ++y) {
    const uint8_t* vr = valid->ptr<uint8_t>(y);
    for (int x = 0; x < cols; ++x) {
      if (vr[x] > kQueued) enqueue_neighbours(y, x, &front);
    }
  }
  std::vector<cv::Vec3f> values;
  for (int ring = 0; ring < rings && !front.empty(); ++ring) {
    // Read every value of the ring before writing any, so a ring only grows from the last.
    values.resize(front.size());
    for (size_t i = 0; i < front.size(); ++i) {
      const int y = front[i] / cols, x = front[i] % cols;
      cv::Vec3f sum(0, 0, 0);
      int count = 0;
      for (int yy = std::max(0, y - 1); yy <= std::min(rows - 1, y + 1); ++yy) {
        const uint8_t* vr = valid->ptr<uint8_t>(yy);
        const cv::Vec3f* cr = color->ptr<cv::Vec3f>(yy);
        for (int xx = std::max(0, x - 1); xx <= std::min(cols - 1, x + 1); ++xx) {
          if (vr[xx] > kQueued) sum += cr[xx], ++count;
        }
      }
      values[i] = sum / static_cast<float>(std::max(count, 1));
    }
    for (size_t i = 0; i < front.size(); ++i) {
      const int y = front[i] / cols, x = front[i] % cols;
      color->at<cv::Vec3f>(y, x) = values[i];
      valid->at<uint8_t>(y, x) = 255;
    }
    std::vector<int> next;
    if (ring + 1 < rings) {
      for (int idx : front) enqueue_neighbours(idx / cols, idx % cols, &next);
    }
    front.swap(next);
  }
  for (int idx : front) valid->at<uint8_t>(idx / cols, idx % cols) = 0;  // queued, never filled
}

// Fills the texels where `valid` is 0 with a smooth interpolation of the valid ones
// (Gortler et al., "The Lumigraph", SIGGRAPH 1996: pull-push), in time linear in the atlas.
void PullPushFill(cv::Mat* color, const cv::Mat& valid) {
  std::vector<cv::Mat> sums, weights;  // level 0 is the atlas
  cv::Mat w;
  valid.convertTo(w, CV_32F, 1.0 / 255);
  cv::Mat channels[3];
  cv::split(*color, channels);
  for (auto& ch : channels) ch = ch.mul(w);
  cv::Mat sum;
  cv::merge(channels, 3, sum);
  sums.push_back(sum), weights.push_back(w);
  while (sums.back().cols > 1 || sums.back().rows > 1) {
    const cv::Mat& s0 = sums.back();
    const cv::Mat& w0 = weights.back();
    const int cols = (s0.cols + 1) / 2, rows = (s0.rows + 1) / 2;
    cv::Mat s1(rows, cols, CV_32FC3, cv::Scalar::all(0)), w1(rows, cols, CV_32F, cv::Scalar(0));
    for (int y = 0; y < s0.rows; ++y) {
      for (int x = 0; x < s0.cols; ++x) {
        s1.at<cv::Vec3f>(y / 2, x / 2) += s0.at<cv::Vec3f>(y, x);
        w1.at<float>(y / 2, x / 2) += w0.at<float>(y, x);
      }
    }
    // Normalise so that a coarse texel is an average, with weight at most 1.
    for (int y = 0; y < rows; ++y) {
      for (int x = 0; x < cols; ++x) {
        const float ww = w1.at<float>(y, x);
        if (ww > 1) s1.at<cv::Vec3f>(y, x) /= ww, w1.at<float>(y, x) = 1;
      }
    }
    sums.push_back(s1), weights.push_back(w1);
  }
  // Push: from the coarsest level down, empty texels take the coarser estimate.
  for (int level = static_cast<int>(sums.size()) - 2; level >= 0; --level) {
    cv::Mat& s = sums[level];
    cv::Mat& ww = weights[level];
    const cv::Mat& sc = sums[level + 1];
    const cv::Mat& wc = weights[level + 1];
    for (int y = 0; y < s.rows; ++y) {
      for (int x = 0; x < s.cols; ++x) {
        const float a = std::min(1.0f, ww.at<float>(y, x));
        const float c = wc.at<float>(y / 2, x / 2);
        const cv::Vec3f coarse = c > 0 ? sc.at<cv::Vec3f>(y / 2, x / 2) / c : cv::Vec3f(0, 0, 0);
        const cv::Vec3f fine = ww.at<float>(y, x) > 0 ? s.at<cv::Vec3f>(y, x) / ww.at<float>(y, x) : coarse;
        s.at<cv::Vec3f>(y, x) = a * fine + (1 - a) * coarse;
        ww.at<float>(y, x) = 1;
      }
    }
  }
  for (int y = 0; y < color->rows; ++y) {
    const uint8_t* v = valid.ptr<uint8_t>(y);
    const cv::Vec3f* s = sums[0].ptr<cv::Vec3f>(y);
    cv::Vec3f* out = color->ptr<cv::Vec3f>(y);
    for (int x = 0; x < color->cols; ++x) {
      if (!v[x]) out[x] = s[x];
    }
  }
}

}  // namespace

void TextureOptions::Check() const {
  atlas.Check();
  if (!(resolution_factor > 0) || resolution_factor > 8) {
    ThrowError("texture: --resolution must be in (0, 8].");
  }
  if (views_per_face < 1 || views_per_face > kMaxViewsPerFace) {
    ThrowError("texture: --views must be in [1, ", kMaxViewsPerFace, "].");
  }
  if (!(min_cos >= 0 && min_cos < 1)) ThrowError("texture: min_cos must be in [0, 1).");
  if (!(border_pixels > 0)) ThrowError("texture: the border fade must be positive.");
  if (padding < 0 || padding > 64) ThrowError("texture: --padding must be in [0, 64] texels.");
}

void TextureStageOptions::Check() const {
  if (workspace.empty()) ThrowError("texture needs --workspace.");
  texture.Check();
}

TriangleMesh TextureMesh(const TriangleMesh& input, const std::vector<TextureView>& views,
                         const TextureOptions& o, TextureSummary* summary_out) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  if (input.faces.empty()) ThrowError("texture: the mesh has no faces.");
  if (views.empty()) ThrowError("texture: no views to take colours from.");
  for (const auto& v : views) {
    if ((v.image.type() != CV_32FC3 && v.image.type() != CV_8UC3) || v.image.cols != v.camera.width ||
        v.image.rows != v.camera.height) {
      ThrowError("texture: image '", v.name, "' does not match its camera's size ",
                 v.camera.width, "x", v.camera.height, ".");
    }
  }
  TriangleMesh mesh = input;
  if (!mesh.HasNormals()) mesh.ComputeVertexNormals();
  const ViewSampler sampler(views, mesh, o);
  const int64_t nf = static_cast<int64_t>(mesh.faces.size());

  // View selection per face: the best few views that see its centre unoccluded.
  std::vector<Candidates> cands(nf);
  std::vector<int> label(nf, -1);
  std::vector<float> ppm(nf, 0);
  {
    Progress progress("texture: view selection", static_cast<size_t>(nf));
#pragma omp parallel for schedule(dynamic, 512)
    for (int64_t f = 0; f < nf; ++f) {
      const auto& t = mesh.faces[f];
      const Eigen::Vector3f p = (mesh.vertices[t[0]] + mesh.vertices[t[1]] + mesh.vertices[t[2]]) / 3.0f;
      const Eigen::Vector3f n = FaceNormal(mesh, static_cast<int>(f));
      Candidates& c = cands[f];
      for (int v = 0; v < static_cast<int>(views.size()); ++v) {
        float x, y;
        const float w = sampler.Weight(v, p, n, &x, &y, true);
        if (w <= 0) continue;
        // Insert into the sorted top list.
        int k = o.views_per_face - 1;
        if (w <= c[k].score) continue;
        while (k > 0 && c[k - 1].score < w) c[k] = c[k - 1], --k;
        c[k] = {v, w};
      }
      if (c[0].view >= 0) {
        label[f] = c[0].view;
        ppm[f] = sampler.PixelsPerMetre(c[0].view, p);
      }
      if (f % 512 == 0) progress.Tick(512);
    }
    progress.Finish();
  }
  std::vector<float> seen_ppm;
  for (float v : ppm) {
    if (v > 0) seen_ppm.push_back(v);
  }
  if (seen_ppm.empty()) ThrowError("texture: no view sees the mesh; check the cameras.");
  std::nth_element(seen_ppm.begin(), seen_ppm.begin() + seen_ppm.size() / 2, seen_ppm.end());
  AtlasOptions ao = o.atlas;
  ao.texels_per_metre = seen_ppm[seen_ppm.size() / 2] * o.resolution_factor;

  const auto atlas_start = std::chrono::steady_clock::now();
  const auto charts = SegmentCharts(mesh, label);
  const UvAtlas atlas = BuildAtlas(mesh, charts, ao);
  const double seconds_atlas =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - atlas_start).count();
  LogInfo("texture: ", atlas.charts, " charts (", atlas.conformal_charts, " conformal), atlas ",
          atlas.size, "x", atlas.size, " at ", std::lround(atlas.texels_per_metre / 1000),
          " texels/mm, ", std::lround(100 * atlas.coverage), "% used");

  ColorLevels levels;
  levels.gains.assign(views.size(), Eigen::Vector3f::Ones());
  if (o.level_colors) {
    levels = LevelColors(mesh, views, sampler, o.vignetting);
    LogInfo("texture: colours levelled over ", views.size(), " views, the views then differ by ",
            std::lround(100 * levels.residual_median), "% (median), vignetting at the corners ",
            FormatPercent(std::exp(-levels.vignetting[0])));
  }

  // Bake, chart by chart (charts never share texels, so threads never write the same one).
  const int size = atlas.size;
  cv::Mat color(size, size, CV_32FC3, cv::Scalar::all(0));
  cv::Mat valid(size, size, CV_8U, cv::Scalar(0)), inside(size, size, CV_8U, cv::Scalar(0));
  std::vector<std::vector<int>> chart_faces(atlas.charts);
  for (int64_t f = 0; f < nf; ++f) chart_faces[atlas.face_chart[f]].push_back(static_cast<int>(f));
  int64_t unseen = 0, covered = 0;
  {
    Progress progress("texture: baking", chart_faces.size());
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : unseen, covered)
    for (int64_t c = 0; c < static_cast<int64_t>(chart_faces.size()); ++c) {
      for (int f : chart_faces[c]) {
        const auto& t = mesh.faces[f];
        const auto& tc = atlas.face_texcoords[f];
        Eigen::Vector2f q[3];
        for (int k = 0; k < 3; ++k) {
          q[k] = Eigen::Vector2f(atlas.texcoords[tc[k]].x() * size, (1 - atlas.texcoords[tc[k]].y()) * size);
        }
        const float area = (q[1] - q[0]).x() * (q[2] - q[0]).y() - (q[1] - q[0]).y() * (q[2] - q[0]).x();
        if (std::abs(area) < 1e-12f) continue;
        const int x0 = std::max(0, static_cast<int>(std::floor(std::min({q[0].x(), q[1].x(), q[2].x()}))));
        const int x1 = std::min(size - 1, static_cast<int>(std::ceil(std::max({q[0].x(), q[1].x(), q[2].x()}))));
        const int y0 = std::max(0, static_cast<int>(std::floor(std::min({q[0].y(), q[1].y(), q[2].y()}))));
        const int y1 = std::min(size - 1, static_cast<int>(std::ceil(std::max({q[0].y(), q[1].y(), q[2].y()}))));
        for (int y = y0; y <= y1; ++y) {
          for (int x = x0; x <= x1; ++x) {
            const Eigen::Vector2f s(x + 0.5f, y + 0.5f);
            const auto edge = [&](int a, int b) {
              return ((q[b] - q[a]).x() * (s - q[a]).y() - (q[b] - q[a]).y() * (s - q[a]).x()) / area;
            };
            const float b0 = edge(1, 2), b1 = edge(2, 0), b2 = edge(0, 1);
            if (b0 < -1e-4f || b1 < -1e-4f || b2 < -1e-4f) continue;
            if (inside.at<uint8_t>(y, x)) continue;  // already baked by a neighbour face
            inside.at<uint8_t>(y, x) = 255;
            ++covered;
            const Eigen::Vector3f p = b0 * mesh.vertices[t[0]] + b1 * mesh.vertices[t[1]] + b2 * mesh.vertices[t[2]];
            Eigen::Vector3f n = b0 * mesh.normals[t[0]] + b1 * mesh.normals[t[1]] + b2 * mesh.normals[t[2]];
            n = n.squaredNorm() > 1e-12f ? n.normalized() : FaceNormal(mesh, f);
            Eigen::Vector3f sum = Eigen::Vector3f::Zero();
            float wsum = 0;
            const auto add = [&](int v) {
              float px, py;
              const float w = sampler.Weight(v, p, n, &px, &py, true);
              if (w <= 0) return;
              sum += w * levels.Apply(views, v, px, py, Bilinear(views[v].image, px, py));
              wsum += w;
            };
            for (const auto& cand : cands[f]) {
              if (cand.view >= 0) add(cand.view);
            }
            if (wsum <= 0) {
              ++unseen;
              continue;
            }
            const Eigen::Vector3f col = sum / wsum;
            color.at<cv::Vec3f>(y, x) = cv::Vec3f(col.x(), col.y(), col.z());
            valid.at<uint8_t>(y, x) = 255;
          }
        }
      }
      progress.Tick();
    }
    progress.Finish();
  }
  // Padding rings around the charts from their own border texels, then every texel still
  // empty (unseen inside a chart, or between charts) by pull-push interpolation.
  Dilate(&color, &valid, o.padding);
  PullPushFill(&color, valid);

  mesh.texcoords = atlas.texcoords;
  mesh.face_texcoords = atlas.face_texcoords;
  mesh.texture = ToByte(color);
  TextureSummary s;
  s.views = static_cast<int>(views.size());
  s.charts = atlas.charts;
  s.conformal_charts = atlas.conformal_charts;
  s.flipped_faces = atlas.flipped_faces;
  s.atlas_size = atlas.size;
  s.texels_per_metre = atlas.texels_per_metre;
  s.coverage = atlas.coverage;
  s.unseen_fraction = covered > 0 ? static_cast<double>(unseen) / covered : 0;
  s.faces_unseen_fraction =
      static_cast<double>(std::count(label.begin(), label.end(), -1)) / static_cast<double>(nf);
  s.gain_min = 1e9, s.gain_max = 0;
  s.vignetting_corner = std::exp(-levels.vignetting[0]);
  s.level_residual = levels.residual_median;
  for (const auto& g : levels.gains) {
    s.gain_min = std::min<double>(s.gain_min, g.minCoeff());
    s.gain_max = std::max<double>(s.gain_max, g.maxCoeff());
  }
  s.seconds_atlas = seconds_atlas;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (summary_out) *summary_out = s;
  return mesh;
}

namespace {

// The photos as taken (WS/images with WS/sparse), resampled into pinhole cameras at up to
// max_size pixels: the texture gets the photos' full detail, not the depth maps' resolution.
std::vector<TextureView> LoadViews(const std::string& ws, int max_size) {
  const std::string sparse_dir = JoinPath(ws, "sparse");
  const std::string images_dir = JoinPath(ws, "images");
  if (!DirExists(sparse_dir)) {
    ThrowError("texture: '", sparse_dir, "' does not exist; run 'facemvs sfm' or 'facemvs import' first.");
  }
  const SparseModel model = ReadSparseModel(sparse_dir);
  // The depth stage may have refined the poses (the views aligned to each other) and focal
  // lengths: the mesh lives in those.
  SparseModel dense;
  if (FileExists(JoinPath(ws, "dense/sparse/images.txt"))) {
    dense = ReadSparseModelText(JoinPath(ws, "dense/sparse"));
  }
  const std::map<int, double> focal_scales = FocalScales(model, dense);
  std::vector<TextureView> views;
  for (const auto& [id, image] : model.images) {
    const std::string path = JoinPath(images_dir, image.name);
    if (!FileExists(path)) {
      ThrowError("texture: image '", path, "' is missing; put the photo there or rerun sfm/import.");
    }
    const cv::Mat photo = ReadImage(path);
    const Camera& camera = model.CameraOf(image);
    if (photo.cols != camera.width || photo.rows != camera.height) {
      ThrowError("texture: image '", path, "' is ", photo.cols, "x", photo.rows,
                 " but its camera is ", camera.width, "x", camera.height, ".");
    }
    TextureView v;
    v.name = image.name;
    v.camera = UndistortedCamera(camera, max_size);
    v.cam_from_world = image.cam_from_world;
    const auto refined = dense.images.find(id);
    if (refined != dense.images.end() && refined->second.name == image.name) {
      v.cam_from_world = refined->second.cam_from_world;
    }
    v.image = UndistortPhoto(photo, camera, v.camera);  // 8-bit: a tenth of a float's memory
    const auto scale = focal_scales.find(camera.camera_id);
    if (scale != focal_scales.end()) ScaleFocalLength(scale->second, &v.camera);
    const std::string mask_path = JoinPath(ws, "masks/" + FileStem(image.name) + ".png");
    if (FileExists(mask_path)) {
      v.mask = ReadGrayImage(mask_path);
      if (v.mask.size() != v.image.size()) {
        cv::resize(v.mask, v.mask, v.image.size(), 0, 0, cv::INTER_NEAREST);
      }
    }
    views.push_back(std::move(v));
  }
  return views;
}

nlohmann::json SummaryJson(const TextureSummary& s) {
  return {{"views", s.views},
          {"charts", s.charts},
          {"conformal_charts", s.conformal_charts},
          {"flipped_faces", s.flipped_faces},
          {"atlas_size", s.atlas_size},
          {"texels_per_mm", s.texels_per_metre / 1000},
          {"atlas_coverage", s.coverage},
          {"unseen_fraction", s.unseen_fraction},
          {"faces_unseen_fraction", s.faces_unseen_fraction},
          {"gain_min", s.gain_min},
          {"gain_max", s.gain_max},
          {"vignetting_corner", s.vignetting_corner},
          {"level_residual", s.level_residual},
          {"seconds_atlas", s.seconds_atlas},
          {"seconds", s.seconds}};
}

void WriteTextured(const TriangleMesh& mesh, const std::string& dir, const std::string& stem) {
  TriangleMesh out = mesh;
  out.texture_name = stem + ".png";
  WriteObjFile(out, JoinPath(dir, stem + ".obj"));
  WriteGlbFile(out, JoinPath(dir, stem + ".glb"));
}

}  // namespace

TextureSummary RunTextureStage(const TextureStageOptions& o) {
  o.Check();
  const std::string mesh_path = o.mesh_path.empty() ? JoinPath(o.workspace, "mesh/mesh.ply") : o.mesh_path;
  if (!FileExists(mesh_path)) {
    ThrowError("texture: '", mesh_path, "' does not exist; run 'facemvs mesh' first.");
  }
  const std::string out_dir = o.out_dir.empty() ? JoinPath(o.workspace, "texture") : o.out_dir;
  const TriangleMesh mesh = ReadMeshFile(mesh_path);
  const std::vector<TextureView> views = LoadViews(o.workspace, o.max_image_size);
  CreateDirs(out_dir);
  nlohmann::json report;
  TextureSummary s;
  WriteTextured(TextureMesh(mesh, views, o.texture, &s), out_dir, "face");
  report["face"] = SummaryJson(s);
  const std::string fit_mesh = JoinPath(o.workspace, "fit/face_3dmm.obj");
  if (o.texture_3dmm && FileExists(fit_mesh)) {
    TextureSummary s3;
    WriteTextured(TextureMesh(ReadObjFile(fit_mesh), views, o.texture, &s3), out_dir, "face_3dmm");
    report["face_3dmm"] = SummaryJson(s3);
  }
  WriteFileAtomic(JoinPath(out_dir, "texture.json"), report.dump(2) + "\n");
  return s;
}

}  // namespace facemvs
