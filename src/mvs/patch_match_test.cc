#include "facemvs/mvs/patch_match.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "facemvs/core/error.h"
#include "facemvs/core/undistort.h"
#include "patch_match_kernel.h"
#include "test_scenes.h"

namespace facemvs {
namespace {

using test::MakeSurface;
using test::Render;
using test::Scene;

// The vectorised cost kernel against the plain one, on random planes that project partly
// outside the source.
TEST(PatchMatchKernel, VectorisedAgreesWithScalar) {
  cv::Mat ref(120, 160, CV_32F), src(110, 150, CV_32F);
  cv::RNG rng(3);
  rng.fill(ref, cv::RNG::UNIFORM, 0.0, 1.0);
  rng.fill(src, cv::RNG::UNIFORM, 0.0, 1.0);
  cv::GaussianBlur(ref, ref, cv::Size(0, 0), 1.0);
  cv::GaussianBlur(src, src, cv::Size(0, 0), 1.0);
  const auto view = [](const cv::Mat& m) {
    internal::PmImage v;
    v.data = m.ptr<float>();
    v.width = m.cols, v.height = m.rows, v.stride = static_cast<int>(m.step1());
    return v;
  };
  const internal::PmQuadImage quads(view(src));
  const internal::PmWindow window(5, 2);
  std::mt19937 gen(7);
  std::uniform_real_distribution<float> u(-1, 1);
  int compared = 0, no_match = 0;
  for (int trial = 0; trial < 200; ++trial) {
    int xs[internal::kPmLanes];
    const int y = 5 + trial % 100;
    for (int l = 0; l < internal::kPmLanes; ++l) xs[l] = 3 + 2 * l + trial % 80;
    internal::PmPatch patch;
    internal::BuildPatch(view(ref), window, 0.1f, y, xs, internal::kPmLanes, &patch);
    // A near-identity homography with a random plane per lane.
    internal::PmSourceGeometry g;
    const float a[9] = {1.0f + 0.05f * u(gen), 0.05f * u(gen), 4 * u(gen),
                        0.05f * u(gen), 1.0f + 0.05f * u(gen), 4 * u(gen),
                        0.0002f * u(gen), 0.0002f * u(gen), 1.0f};
    std::copy(a, a + 9, g.a);
    g.b[0] = 2 * u(gen), g.b[1] = 2 * u(gen), g.b[2] = 0.01f * u(gen);
    alignas(32) float m0[8], m1[8], m2[8];
    for (int l = 0; l < 8; ++l) m0[l] = 0.01f * u(gen), m1[l] = 0.01f * u(gen), m2[l] = 0.5f * u(gen);
    float fast[8], plain[8];
    internal::EvaluatePatch(patch, window, quads, g, m0, m1, m2, fast);
    internal::EvaluatePatchScalar(patch, window, quads, g, m0, m1, m2, plain);
    for (int l = 0; l < 8; ++l) {
      ASSERT_NEAR(fast[l], plain[l], 2e-4) << "trial " << trial << " lane " << l;
      ++compared;
      no_match += plain[l] == internal::kPmNoMatch;
    }
  }
  // Both branches were exercised.
  EXPECT_GT(no_match, 10);
  EXPECT_LT(no_match, compared - 100);
}

// The vectorised patch set-up (weights, centred intensities, variance) against the plain one,
// at the borders, with fewer than eight lanes, and on a flat patch that has no texture.
TEST(PatchMatchKernel, VectorisedPatchAgreesWithScalar) {
  cv::Mat ref(60, 90, CV_32F);
  cv::RNG rng(5);
  rng.fill(ref, cv::RNG::UNIFORM, 0.0, 1.0);
  cv::GaussianBlur(ref, ref, cv::Size(0, 0), 1.0);
  ref(cv::Rect(60, 30, 30, 30)).setTo(0.4);  // flat corner
  const internal::PmImage view{ref.ptr<float>(), ref.cols, ref.rows, static_cast<int>(ref.step1())};
  int compared = 0, flat = 0;
  for (const auto& [radius, step] : {std::pair{5, 2}, std::pair{3, 1}, std::pair{10, 3}}) {
    const internal::PmWindow window(radius, step);
    for (int trial = 0; trial < 60; ++trial) {
      const int y = trial % ref.rows, lanes = 1 + trial % internal::kPmLanes;
      int xs[internal::kPmLanes];
      for (int l = 0; l < lanes; ++l) xs[l] = (trial * 7 + 11 * l) % ref.cols;
      internal::PmPatch fast, plain;
      internal::BuildPatch(view, window, 0.1f, y, xs, lanes, &fast);
      internal::BuildPatchScalar(view, window, 0.1f, y, xs, lanes, &plain);
      ASSERT_EQ(fast.samples, plain.samples);
      ASSERT_EQ(fast.lanes, plain.lanes);
      for (int l = 0; l < lanes; ++l) {
        ASSERT_EQ(fast.x[l], plain.x[l]);
        ASSERT_NEAR(fast.var_r[l], plain.var_r[l], 1e-6 * plain.var_r[l] + 1e-9);
        EXPECT_EQ(fast.var_r[l] > internal::kPmMinVariance,
                  plain.var_r[l] > internal::kPmMinVariance);
        flat += !(plain.var_r[l] > internal::kPmMinVariance);
        for (int k = 0; k < plain.samples; ++k) {
          ASSERT_NEAR(fast.w[k][l], plain.w[k][l], 1e-6) << "sample " << k << " lane " << l;
          ASSERT_NEAR(fast.r[k][l], plain.r[k][l], 1e-6) << "sample " << k << " lane " << l;
        }
        ++compared;
      }
    }
  }
  EXPECT_GT(flat, 3);
  EXPECT_GT(compared - flat, 300);
}

// The geometric term against a reprojection in double precision: a reference pixel at a
// depth, into the source, the source's depth at the nearest pixel, and back. Lanes that fall
// behind the source, outside it, or on a hole get the cap; the vectorised and the plain
// kernels agree with the reference and with each other.
TEST(PatchMatchKernel, ForwardBackwardErrorsAgreeWithAReprojection) {
  Eigen::Matrix3d k;
  k << 600, 0, 319.5, 0, 600, 239.5, 0, 0, 1;
  const Eigen::Matrix3d k_inv = k.inverse();
  // The source's depth map: a slanted plane z = 1 + 0.2 x (source coordinates), a hole.
  cv::Mat map(480, 640, CV_32F);
  for (int v = 0; v < map.rows; ++v) {
    for (int u = 0; u < map.cols; ++u) {
      const Eigen::Vector3d ray = k_inv * Eigen::Vector3d(u, v, 1);
      map.at<float>(v, u) = static_cast<float>(1 / (1 - 0.2 * ray.x()));
    }
  }
  map(cv::Rect(300, 200, 80, 60)).setTo(0);
  std::mt19937 gen(11);
  std::uniform_real_distribution<double> u(0, 1);
  const double cap = 3;
  int compared = 0, capped = 0, small = 0, behind = 0, outside = 0, hole = 0;
  for (const double yaw_deg : {20.0, 150.0}) {
    const double yaw = yaw_deg * M_PI / 180;
    Eigen::Matrix3d r;  // source_from_ref
    r << std::cos(yaw), 0, -std::sin(yaw), 0, 1, 0, std::sin(yaw), 0, std::cos(yaw);
    const Eigen::Vector3d t(0.3, 0.01, 0.05);
    internal::PmSourceGeometry g;
    internal::PmBackProjection back;
    const Eigen::Matrix3d a = k * r * k_inv, m = k * r.transpose() * k_inv;
    const Eigen::Vector3d b = k * t, c = k * r.transpose() * t;
    for (int i = 0; i < 9; ++i) g.a[i] = static_cast<float>(a(i / 3, i % 3));
    for (int i = 0; i < 9; ++i) back.m[i] = static_cast<float>(m(i / 3, i % 3));
    for (int i = 0; i < 3; ++i) g.b[i] = static_cast<float>(b(i));
    for (int i = 0; i < 3; ++i) back.c[i] = static_cast<float>(c(i));
    back.depth = map.ptr<float>();
    back.width = map.cols, back.height = map.rows, back.stride = static_cast<int>(map.step1());
    for (int trial = 0; trial < 300; ++trial) {
      float x[internal::kPmLanes], depth[internal::kPmLanes];
      const float y = static_cast<float>(static_cast<int>(u(gen) * 480));
      for (int l = 0; l < internal::kPmLanes; ++l) {
        x[l] = static_cast<float>(static_cast<int>(u(gen) * 640));
        // Odd lanes near the plane's depth (n . (R d ray + t) = 1), even lanes anywhere.
        const Eigen::Vector3d n(-0.2, 0, 1), ray = k_inv * Eigen::Vector3d(x[l], y, 1);
        const double on_plane = (1 - n.dot(t)) / n.dot(r * ray);
        const double jitter = 1 + 0.004 * (u(gen) - 0.5), anywhere = 0.3 + 1.5 * u(gen);
        depth[l] = static_cast<float>(l % 2 && on_plane > 0 ? on_plane * jitter : anywhere);
      }
      float fast[internal::kPmLanes], plain[internal::kPmLanes];
      internal::ForwardBackwardErrors(g, back, x, y, depth, static_cast<float>(cap), fast);
      internal::ForwardBackwardErrorsScalar(g, back, x, y, depth, static_cast<float>(cap), plain);
      for (int l = 0; l < internal::kPmLanes; ++l) {
        const Eigen::Vector3d point = depth[l] * (k_inv * Eigen::Vector3d(x[l], y, 1));
        const Eigen::Vector3d in_source = r * point + t;
        double expected = cap;
        const Eigen::Vector3d q = k * in_source;
        const double sx = q.x() / q.z(), sy = q.y() / q.z();
        if (in_source.z() <= 0) {
          ++behind;
        } else if (!(sx > -0.5 && sy > -0.5 && sx < 639.5 && sy < 479.5)) {
          ++outside;
        } else {
          // A projection this close to a pixel's edge may take either pixel in float.
          if (std::abs(sx - std::floor(sx) - 0.5) < 1e-3 ||
              std::abs(sy - std::floor(sy) - 0.5) < 1e-3) {
            continue;
          }
          const double ds = map.at<float>(static_cast<int>(std::lround(sy)),
                                          static_cast<int>(std::lround(sx)));
          if (ds <= 0) {
            ++hole;
          } else {
            const Eigen::Vector3d p =
                k * (r.transpose() * (ds * (k_inv * Eigen::Vector3d(sx, sy, 1)) - t));
            if (p.z() > 0) {
              expected = std::min(cap, std::hypot(p.x() / p.z() - x[l], p.y() / p.z() - y));
            }
          }
        }
        ASSERT_NEAR(plain[l], expected, 2e-3) << "yaw " << yaw_deg << " trial " << trial;
        ASSERT_NEAR(fast[l], expected, 2e-3) << "yaw " << yaw_deg << " trial " << trial;
        ++compared;
        capped += expected == cap;
        small += expected < 0.5;
      }
    }
  }
  // Every branch was exercised, and errors between 0 and the cap were measured.
  EXPECT_GT(behind, 50);
  EXPECT_GT(outside, 50);
  EXPECT_GT(hole, 5);
  EXPECT_GT(small, 20);
  EXPECT_GT(compared - capped, 500);
}

// The identity warp of a patch onto itself has cost 0; a shifted one does not.
TEST(PatchMatchKernel, SelfMatchIsPerfect) {
  cv::Mat image(64, 64, CV_32F);
  cv::RNG(5).fill(image, cv::RNG::UNIFORM, 0.0, 1.0);
  internal::PmImage v{image.ptr<float>(), 64, 64, 64};
  const internal::PmQuadImage quads(v);
  const internal::PmWindow window(4, 1);
  int xs[8];
  for (int l = 0; l < 8; ++l) xs[l] = 10 + 3 * l;
  internal::PmPatch patch;
  internal::BuildPatch(v, window, 0.2f, 30, xs, 8, &patch);
  internal::PmSourceGeometry g{{1, 0, 0, 0, 1, 0, 0, 0, 1}, {0, 0, 0}};
  alignas(32) float zero[8] = {}, cost[8];
  internal::EvaluatePatch(patch, window, quads, g, zero, zero, zero, cost);
  for (float c : cost) EXPECT_NEAR(c, 0.0f, 1e-4);
  g.a[2] = 2.5f;
  internal::EvaluatePatch(patch, window, quads, g, zero, zero, zero, cost);
  for (float c : cost) EXPECT_GT(c, 0.5f);
}

struct DepthErrors {
  double median_relative = 1, coverage = 0, median_normal_deg = 90;
};

DepthErrors Measure(const Scene& s, const PatchMatchResult& r, int id) {
  const SparseModel& model = s.model;
  const Camera& camera = model.CameraOf(model.images.at(id));
  const Eigen::Matrix3d k_inv = camera.CalibrationMatrix().inverse();
  const cv::Mat& truth = s.depths.at(id);
  std::vector<double> errors, normal_errors;
  int truth_pixels = 0;
  for (int y = 1; y + 1 < truth.rows; ++y) {
    for (int x = 1; x + 1 < truth.cols; ++x) {
      const float t = truth.at<float>(y, x);
      if (t <= 0) continue;
      ++truth_pixels;
      const float d = r.depth.at<float>(y, x);
      if (d <= 0) continue;
      errors.push_back(std::abs(d - t) / t);
      const auto point = [&](int px, int py) {
        return Eigen::Vector3d(truth.at<float>(py, px) * (k_inv * Eigen::Vector3d(px + 0.5, py + 0.5, 1)));
      };
      if (truth.at<float>(y, x + 1) <= 0 || truth.at<float>(y + 1, x) <= 0) continue;
      const Eigen::Vector3d n =
          (point(x + 1, y) - point(x, y)).cross(point(x, y + 1) - point(x, y)).normalized();
      const cv::Vec3f e = r.normal.at<cv::Vec3f>(y, x);
      const double c = std::abs(n.dot(Eigen::Vector3d(e[0], e[1], e[2])));
      normal_errors.push_back(std::acos(std::min(1.0, c)) * 180 / M_PI);
    }
  }
  DepthErrors out;
  if (errors.empty()) return out;
  std::sort(errors.begin(), errors.end());
  std::sort(normal_errors.begin(), normal_errors.end());
  out.median_relative = errors[errors.size() / 2];
  out.coverage = static_cast<double>(errors.size()) / truth_pixels;
  out.median_normal_deg = normal_errors[normal_errors.size() / 2];
  return out;
}

class PatchMatchScene : public ::testing::TestWithParam<bool> {};

// Two sources 25 and 50 degrees away, as in a 10-photo walk-around: a fronto-parallel window
// does not fit there; slanted planes do.
TEST_P(PatchMatchScene, WideBaselineDepthAndNormals) {
  const Scene s = Render(MakeSurface(GetParam()), {0.0, -25.0, 25.0, 50.0});
  PatchMatchOptions o;
  const std::vector<int> sources = SelectPatchMatchSources(s.model, 1, 0.6, o);
  ASSERT_EQ(sources.size(), 3u);
  const PatchMatchResult r = ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2}, o);
  const DepthErrors e = Measure(s, r, 1);
  std::printf("%s, sources 25/25/50 degrees: coverage %.3f, median relative depth error %.2e, "
              "median normal error %.2f deg, %.0f M evaluations\n",
              GetParam() ? "plane" : "sphere", e.coverage, e.median_relative, e.median_normal_deg,
              r.evaluations / 1e6);
  EXPECT_LE(e.median_relative, 5e-4);
  EXPECT_GE(e.coverage, 0.85);
  EXPECT_LE(e.median_normal_deg, 3.0);
}

INSTANTIATE_TEST_SUITE_P(PlaneAndSphere, PatchMatchScene, ::testing::Bool(),
                         [](const auto& info) { return info.param ? "plane" : "sphere"; });

// Pixels whose own patch is flat match under no plane: they are left out from the start
// (no evaluations, no depth) and the textured rest is as accurate as before.
TEST(PatchMatch, FlatPixelsAreLeftOut) {
  Scene s = Render(MakeSurface(true), {0.0, -25.0, 25.0, 50.0});
  PatchMatchOptions o;
  const std::vector<int> sources = SelectPatchMatchSources(s.model, 1, 0.6, o);
  const PatchMatchResult full =
      ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2}, o);
  cv::Mat& ref = s.images.at(1);
  const cv::Rect band(0, 0, ref.cols / 3, ref.rows);
  ref(band).setTo(cv::Scalar::all(128));
  const PatchMatchResult cut = ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2}, o);
  const cv::Rect inner(0, 0, band.width - o.window_radius - 1, ref.rows);
  EXPECT_GT(cv::countNonZero(full.depth(inner) > 0), inner.area() / 2);
  EXPECT_EQ(cv::countNonZero(cut.depth(inner) > 0), 0);
  std::printf("a third of the view flat: %.1f M evaluations, against %.1f M\n",
              cut.evaluations / 1e6, full.evaluations / 1e6);
  EXPECT_LT(cut.evaluations, 0.8 * full.evaluations);
  s.depths.at(1)(band).setTo(0);
  const DepthErrors e = Measure(s, cut, 1);
  EXPECT_LE(e.median_relative, 5e-4);
  EXPECT_GE(e.coverage, 0.85);
}

// Full-size matching that starts from a quick pass on smaller copies (what the depth stage's
// alignment pass leaves) skips the levels no larger than it and is as accurate.
TEST(PatchMatch, StartsFromAnEarlierSmallerResult) {
  const Scene s = Render(MakeSurface(false), {0.0, -25.0, 25.0, 50.0});
  PatchMatchOptions o;
  const std::vector<int> sources = SelectPatchMatchSources(s.model, 1, 0.6, o);
  const PatchMatchResult full =
      ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2}, o);
  SparseModel small = s.model;
  std::map<int, cv::Mat> small_images;
  for (auto& [id, camera] : small.cameras) camera = UndistortedCamera(camera, 384);
  for (const auto& [id, image] : s.images) {
    const Camera& c = small.CameraOf(small.images.at(id));
    cv::resize(image, small_images[id], cv::Size(c.width, c.height), 0, 0, cv::INTER_AREA);
  }
  PatchMatchOptions quick = o;
  quick.levels = 2;
  const PatchMatchResult start =
      ComputePatchMatchDepth(small, small_images, 1, sources, {0.3, 1.2}, quick);
  const PatchMatchResult r = ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2}, o,
                                                    cv::Mat(), nullptr, &start);
  const DepthErrors e_full = Measure(s, full, 1), e = Measure(s, r, 1);
  std::printf(
      "from a 384 px pass: %.1f M evaluations (full pyramid %.1f M), coverage %.3f (%.3f), "
      "median relative error %.2e (%.2e)\n",
      r.evaluations / 1e6, full.evaluations / 1e6, e.coverage, e_full.coverage, e.median_relative,
      e_full.median_relative);
  // 640 -> 320 -> 160 without it; only the 640 level with it.
  EXPECT_LT(r.evaluations, 0.9 * full.evaluations);
  EXPECT_LE(e.median_relative, std::max(5e-4, 1.1 * e_full.median_relative));
  EXPECT_GE(e.coverage, e_full.coverage - 0.01);
  EXPECT_LE(e.median_normal_deg, 3.0);
}

// Same seed, same result, whatever the number of threads.
TEST(PatchMatch, DeterministicAcrossThreads) {
  const Scene s = Render(MakeSurface(false), {0.0, -20.0, 20.0});
  PatchMatchOptions o;
  o.levels = 2;
  const std::vector<int> sources = SelectPatchMatchSources(s.model, 1, 0.6, o);
  const int threads = cv::getNumThreads();
  cv::setNumThreads(1);
  const PatchMatchResult one = ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2}, o);
  cv::setNumThreads(std::max(2, threads));
  const PatchMatchResult two = ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2}, o);
  cv::setNumThreads(threads);
  EXPECT_EQ(cv::norm(one.depth, two.depth, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(one.normal, two.normal, cv::NORM_INF), 0.0);
}

// The geometric pass judges max_cost on the photometric part: a pixel that matches well is
// kept although a source has a hole there (its geometric term is then at its cap).
TEST(PatchMatch, GeometricPassKeepsGoodMatchesWhereASourceHasAHole) {
  const Scene s = Render(MakeSurface(false), {0.0, -20.0, 20.0});
  PatchMatchOptions o;
  o.max_cost = 0.45;  // below what a hole's capped geometric term adds to a perfect match
  const std::vector<int> sources = SelectPatchMatchSources(s.model, 1, 0.6, o);
  ASSERT_EQ(sources.size(), 2u);
  const PatchMatchResult first =
      ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2}, o);
  std::map<int, cv::Mat> source_depths = {
      {sources[0], s.depths.at(sources[0])},
      {sources[1], cv::Mat::zeros(s.depths.at(sources[1]).size(), CV_32F)}};
  const PatchMatchResult kept = ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2}, o,
                                                       cv::Mat(), &source_depths, &first);
  PatchMatchOptions total = o;
  total.geometric_photometric_limit = false;
  const PatchMatchResult lost = ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2},
                                                       total, cv::Mat(), &source_depths, &first);
  const DepthErrors e_first = Measure(s, first, 1), e_kept = Measure(s, kept, 1),
                    e_lost = Measure(s, lost, 1);
  std::printf(
      "coverage: photometric pass %.3f, geometric pass %.3f (judged on the whole cost "
      "%.3f); median relative error %.2e\n",
      e_first.coverage, e_kept.coverage, e_lost.coverage, e_kept.median_relative);
  EXPECT_GE(e_kept.coverage, 0.95 * e_first.coverage);
  EXPECT_LE(e_kept.median_relative, 5e-4);
  EXPECT_LT(e_lost.coverage, 0.5 * e_kept.coverage);
  for (int y = 0; y < kept.depth.rows; ++y) {
    for (int x = 0; x < kept.depth.cols; ++x) {
      if (kept.depth.at<float>(y, x) > 0) {
        ASSERT_LE(kept.cost.at<float>(y, x), o.max_cost);
      }
    }
  }
}

// The cost the geometric pass reports (and judges max_cost on) is what its kept planes score
// photometrically: kept beside each plane as the sweep chose it, not scored again.
TEST(PatchMatch, GeometricPassCostIsThePhotometricCostOfItsPlanes) {
  const Scene s = Render(MakeSurface(false), {0.0, -20.0, 20.0, 40.0});
  PatchMatchOptions o;
  const std::vector<int> sources = SelectPatchMatchSources(s.model, 1, 0.6, o);
  ASSERT_GE(sources.size(), 2u);
  const PatchMatchResult first =
      ComputePatchMatchDepth(s.model, s.images, 1, sources, {0.3, 1.2}, o);
  std::map<int, cv::Mat> source_depths;
  for (int id : sources) source_depths[id] = s.depths.at(id) * 1.002;  // a little off: a cost
  const PatchMatchResult geometric = ComputePatchMatchDepth(
      s.model, s.images, 1, sources, {0.3, 1.2}, o, cv::Mat(), &source_depths, &first);
  PatchMatchOptions score_only = o;  // the geometric pass's planes, scored and kept as they are
  score_only.levels = 1;
  score_only.resumed_iterations = 0;
  const PatchMatchResult scored = ComputePatchMatchDepth(
      s.model, s.images, 1, sources, {0.3, 1.2}, score_only, cv::Mat(), nullptr, &geometric);
  PatchMatchOptions total = o;  // judged on the whole cost: that cost, geometric part included
  total.geometric_photometric_limit = false;
  const PatchMatchResult whole = ComputePatchMatchDepth(
      s.model, s.images, 1, sources, {0.3, 1.2}, total, cv::Mat(), &source_depths, &first);
  // The largest difference from the photometric score of the same planes, over the pixels
  // with a plane, and how many those are.
  const auto largest_difference = [&](const PatchMatchResult& r, int* compared) {
    double largest = 0;
    *compared = 0;
    for (int y = 0; y < r.depth.rows; ++y) {
      for (int x = 0; x < r.depth.cols; ++x) {
        if (!(r.raw_depth.at<float>(y, x) > 0)) continue;
        ++*compared;
        const float d = r.cost.at<float>(y, x) - scored.cost.at<float>(y, x);
        largest = std::max(largest, static_cast<double>(std::abs(d)));
      }
    }
    return largest;
  };
  int compared = 0, whole_compared = 0;
  const double largest = largest_difference(geometric, &compared);
  const double whole_largest = largest_difference(whole, &whole_compared);
  std::printf("%d pixels, largest difference %.2e (the whole cost: %.2e)\n", compared, largest,
              whole_largest);
  EXPECT_GT(compared, 20000);
  EXPECT_LE(largest, 1e-4);
  EXPECT_GT(whole_largest, 0.01);
}

TEST(PatchMatch, BadOptions) {
  PatchMatchOptions o;
  o.window_radius = 0;
  EXPECT_THROW(o.Check(), Error);
  o = PatchMatchOptions();
  o.levels = 0;
  EXPECT_THROW(o.Check(), Error);
  o = PatchMatchOptions();
  o.max_angle_deg = 1;
  EXPECT_THROW(o.Check(), Error);
  o = PatchMatchOptions();
  o.fine_far_directions = 3;
  EXPECT_THROW(o.Check(), Error);
  o.fine_far_directions = 0;
  EXPECT_NO_THROW(o.Check());
  o.geometric_far_directions = 1;
  EXPECT_THROW(o.Check(), Error);
  o.geometric_far_directions = 2;
  o.resumed_iterations = -1;
  EXPECT_THROW(o.Check(), Error);
  o.resumed_iterations = 0;
  EXPECT_NO_THROW(o.Check());
}

}  // namespace
}  // namespace facemvs
