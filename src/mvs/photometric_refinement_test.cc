#include "facemvs/mvs/photometric_refinement.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core.hpp>

#include "facemvs/core/error.h"
#include "facemvs/mvs/plane_sweep.h"
#include "test_scenes.h"
#include "view_selection.h"

namespace facemvs {
namespace {

using test::MakeSurface;
using test::Render;
using test::Scene;

// How well the poses triangulate the true surface: points of view 1's true depth map, seen
// exactly by every pair of views, triangulated with `poses` and aligned to the truth by a
// similarity (without `align`, as they are). RMS distance in millimetres.
double TriangulationRmsMm(const Scene& s, const std::map<int, Rigid3d>& poses, bool align = true) {
  const Camera& camera = s.model.cameras.at(1);
  const Eigen::Matrix3d k_inv = camera.CalibrationMatrix().inverse();
  const cv::Mat& depth = s.depths.at(1);
  std::vector<Eigen::Vector3d> truth, estimated;
  const Rigid3d world_from_1 = s.model.images.at(1).cam_from_world.Inverse();
  for (int y = 0; y < depth.rows; y += 12) {
    for (int x = 0; x < depth.cols; x += 12) {
      const float d = depth.at<float>(y, x);
      if (d <= 0) continue;
      const Eigen::Vector3d point =
          world_from_1 * (d * (k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1)));
      for (const auto& [i, pi] : poses) {
        for (const auto& [j, pj] : poses) {
          if (j <= i) continue;
          const Eigen::Vector3d a = s.model.images.at(i).cam_from_world * point;
          const Eigen::Vector3d b = s.model.images.at(j).cam_from_world * point;
          Eigen::Vector3d p;
          if (!TriangulatePoint(pi, a.head<2>() / a.z(), pj, b.head<2>() / b.z(), &p)) continue;
          truth.push_back(point);
          estimated.push_back(p);
        }
      }
    }
  }
  Eigen::Matrix3Xd from(3, estimated.size()), to(3, truth.size());
  for (size_t i = 0; i < truth.size(); ++i) from.col(i) = estimated[i], to.col(i) = truth[i];
  const Sim3d sim = align ? Sim3d::Estimate(from, to) : Sim3d();
  double sum = 0;
  for (size_t i = 0; i < truth.size(); ++i) sum += (sim * estimated[i] - truth[i]).squaredNorm();
  return 1000 * std::sqrt(sum / truth.size());
}

// The views' grey images, and their true depth and normals as the coarse surface.
void TrueViews(const Scene& s, std::map<int, cv::Mat>* gray, std::map<int, CoarseView>* coarse) {
  for (const auto& [id, image] : s.images) {
    (*gray)[id] = mvs_internal::ToGrayFloat(image);
    const Camera& camera = s.model.CameraOf(s.model.images.at(id));
    (*coarse)[id] = {s.depths.at(id), NormalsFromDepth(camera, s.depths.at(id))};
  }
}

// Five views of a textured sphere, one turned by 0.2 degrees and shifted by 1 mm (about 3 px): the
// 2D matches through the true surface put it back.
TEST(PhotometricRefinement, TurnedViewIsPutBack) {
  const Scene s = Render(MakeSurface(false), {0.0, -15.0, 15.0, -30.0, 30.0});
  std::map<int, cv::Mat> gray;
  std::map<int, CoarseView> coarse;
  TrueViews(s, &gray, &coarse);
  SparseModel perturbed = s.model;
  Rigid3d turn;
  turn.rotation = Eigen::AngleAxisd(0.2 * M_PI / 180, Eigen::Vector3d(0.3, 1, 0.2).normalized());
  turn.translation = Eigen::Vector3d(0.001, -0.0005, 0);
  perturbed.images.at(3).cam_from_world = turn * perturbed.images.at(3).cam_from_world;
  std::map<int, Rigid3d> before;
  for (const auto& [id, image] : perturbed.images) before[id] = image.cam_from_world;
  PhotometricRefinementOptions o;
  PhotometricRefinementSummary summary;
  const PhotometricRefinement result =
      RefinePosesPhotometric(perturbed, gray, perturbed, coarse, o, &summary);
  const std::map<int, Rigid3d>& after = result.cam_from_world;
  const double rms_truth = TriangulationRmsMm(s, [&] {
    std::map<int, Rigid3d> t;
    for (const auto& [id, image] : s.model.images) t[id] = image.cam_from_world;
    return t;
  }());
  const double rms_before = TriangulationRmsMm(s, before), rms_after = TriangulationRmsMm(s, after);
  std::printf(
      "%d of %d views refined (%d agree), %d points, %d matches, offsets median %.2f px, "
      "points alone %.3f px, residual %.3f px; true surface triangulated by every pair: RMS "
      "%.3f mm (true poses %.3f) -> %.3f mm\n",
      summary.refined, summary.views, summary.agreeing, summary.points, summary.observations,
      summary.offset_median_px, summary.points_only_residual_px, summary.residual_median_px,
      rms_before, rms_truth, rms_after);
  // The turned view's matches disagree, so every view is adjusted.
  EXPECT_LT(summary.agreeing, 5);
  ASSERT_EQ(after.size(), 5u);
  EXPECT_TRUE(result.focal_scale.empty());  // not refined by default
  // Refined, the focal length (right here) stays within a few tenths of a percent (measured
  // 0.9976; on so small a subject it trades off with the cameras' distance).
  o.refine_focal = true;
  const PhotometricRefinement with_focal =
      RefinePosesPhotometric(perturbed, gray, perturbed, coarse, o);
  ASSERT_EQ(with_focal.focal_scale.count(1), 1u);
  std::printf("focal length scale %.5f\n", with_focal.focal_scale.at(1));
  EXPECT_NEAR(with_focal.focal_scale.at(1), 1.0, 0.004);
  EXPECT_EQ(with_focal.cam_from_world.size(), 5u);
  EXPECT_GT(rms_before, 0.5);
  EXPECT_LT(rms_after, 0.1 * rms_before);
  EXPECT_LT(summary.residual_median_px, 0.2);
  // The frame is kept: the surface stays where it was, though one view was wrong.
  const double unaligned = TriangulationRmsMm(s, after, false);
  std::printf("without the similarity: %.3f mm\n", unaligned);
  EXPECT_LT(unaligned, 0.3);
}

// Exact cameras: the points alone explain every view's matches (0.04-0.08 px), so no pose
// moves. (Adjusted anyway, the shared scan's exact cameras moved by 0.06 degrees, median, and
// its fused accuracy median went 0.066 -> 0.080 mm.)
TEST(PhotometricRefinement, ExactCamerasKeepTheirPoses) {
  const Scene s = Render(MakeSurface(false), {0.0, -15.0, 15.0, -30.0, 30.0});
  std::map<int, cv::Mat> gray;
  std::map<int, CoarseView> coarse;
  TrueViews(s, &gray, &coarse);
  PhotometricRefinementOptions o;
  PhotometricRefinementSummary summary;
  const PhotometricRefinement result =
      RefinePosesPhotometric(s.model, gray, s.model, coarse, o, &summary);
  std::printf("%d of %d views agree, points alone %.3f px\n", summary.agreeing, summary.views,
              summary.points_only_residual_px);
  EXPECT_EQ(summary.agreeing, 5);
  EXPECT_TRUE(result.cam_from_world.empty());
  EXPECT_LT(summary.points_only_residual_px, o.agree_px);
  // With the test off, the adjustment moves them.
  o.agree_px = 0;
  PhotometricRefinementSummary adjusted;
  EXPECT_EQ(RefinePosesPhotometric(s.model, gray, s.model, coarse, o, &adjusted)
                .cam_from_world.size(),
            5u);
  EXPECT_EQ(adjusted.agreeing, 0);
}

// Every view's focal length 2 % long, as the face-aware recovery can leave it: the shared scale
// comes back, and with it the surface's size against the cameras (what the photos fix: the
// focal length trades off with the cameras' distance, a dolly zoom that a sphere of 0.12 at
// 0.6 barely shows; measured 0.9757 against 0.9804, the size 0.9827 -> 1.0026).
TEST(PhotometricRefinement, LongFocalLengthIsCorrected) {
  const Scene s = Render(MakeSurface(false), {0.0, -15.0, 15.0, -30.0, 30.0});
  std::map<int, cv::Mat> gray;
  std::map<int, CoarseView> coarse;
  SparseModel perturbed = s.model;
  ScaleFocalLength(1.02, &perturbed.cameras.at(1));
  for (const auto& [id, image] : s.images) {
    gray[id] = mvs_internal::ToGrayFloat(image);
    const Camera& camera = perturbed.CameraOf(perturbed.images.at(id));
    coarse[id] = {s.depths.at(id), NormalsFromDepth(camera, s.depths.at(id))};
  }
  // The size of the surface the cameras triangulate: points of view 1's true depth map seen
  // by views 4 and 5 (60 degrees apart), against the truth, camera centres held.
  const auto size_ratio = [&](const SparseModel& model, const std::map<int, Rigid3d>& poses) {
    const Camera& truth = s.model.cameras.at(1);
    const Eigen::Matrix3d k_inv = model.cameras.at(1).CalibrationMatrix().inverse();
    const Rigid3d world_from_1 = s.model.images.at(1).cam_from_world.Inverse();
    std::vector<double> ratios;
    const Eigen::Vector3d centre(0, 0, 0.6);
    for (int y = 0; y < 480; y += 16) {
      for (int x = 0; x < 640; x += 16) {
        const float d = s.depths.at(1).at<float>(y, x);
        if (d <= 0) continue;
        const Eigen::Vector3d point = world_from_1 * (d * (truth.CalibrationMatrix().inverse() *
                                                           Eigen::Vector3d(x + 0.5, y + 0.5, 1)));
        Eigen::Vector2d rays[2];
        int i = 0;
        for (int id : {4, 5}) {
          const Eigen::Vector3d in_cam = s.model.images.at(id).cam_from_world * point;
          const Eigen::Vector3d pixel = truth.CalibrationMatrix() * in_cam / in_cam.z();
          rays[i++] = (k_inv * pixel).head<2>();
        }
        Eigen::Vector3d p;
        if (!TriangulatePoint(poses.at(4), rays[0], poses.at(5), rays[1], &p)) continue;
        if ((point - centre).norm() < 0.05) continue;
        ratios.push_back((p - centre).norm() / (point - centre).norm());
      }
    }
    std::nth_element(ratios.begin(), ratios.begin() + ratios.size() / 2, ratios.end());
    return ratios[ratios.size() / 2];
  };
  std::map<int, Rigid3d> before;
  for (const auto& [id, image] : perturbed.images) before[id] = image.cam_from_world;
  PhotometricRefinementOptions o;
  o.refine_focal = true;
  const PhotometricRefinement result =
      RefinePosesPhotometric(perturbed, gray, perturbed, coarse, o);
  ASSERT_EQ(result.cam_from_world.size(), 5u);
  ASSERT_EQ(result.focal_scale.count(1), 1u);
  SparseModel refined = perturbed;
  ScaleFocalLength(result.focal_scale.at(1), &refined.cameras.at(1));
  const double size_before = size_ratio(perturbed, before);
  const double size_after = size_ratio(refined, result.cam_from_world);
  std::printf("focal length scale %.5f (the truth %.5f); the surface's size %.4f -> %.4f\n",
              result.focal_scale.at(1), 1 / 1.02, size_before, size_after);
  EXPECT_NEAR(result.focal_scale.at(1), 1 / 1.02, 0.007);
  EXPECT_LT(size_before, 0.99);
  EXPECT_NEAR(size_after, 1.0, 0.004);
  o.refine_focal = false;
  EXPECT_TRUE(RefinePosesPhotometric(perturbed, gray, perturbed, coarse, o).focal_scale.empty());
}

TEST(PhotometricRefinement, BadOptions) {
  PhotometricRefinementOptions o;
  o.min_ncc = 1.5;
  EXPECT_THROW(o.Check(), Error);
  o = PhotometricRefinementOptions();
  o.search_radius = 0;
  EXPECT_THROW(o.Check(), Error);
  o = PhotometricRefinementOptions();
  o.agree_px = -0.1;
  EXPECT_THROW(o.Check(), Error);
}

}  // namespace
}  // namespace facemvs
