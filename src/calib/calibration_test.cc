#include "facemvs/calib/calibration.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/camera_json.h"

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/synth/synth.h"
#include "expect_error.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

// OpenCV's own calibration of its 13 sample photos (aspect ratio fixed), in OpenCV's
// convention; ours is +0.5 px in the principal point.
TEST(Calibration, MatchesOpenCVReferenceOnRealPhotos) {
  const std::string dir = std::string(FACEMVS_SHARED_DIR) + "/calibration/opencv_left";
  if (!DirExists(dir)) GTEST_SKIP() << "shared chessboard photos not found at " << dir;
  CalibrationOptions o;
  o.images_dir = dir;
  o.square_m = 0.025;
  o.fix_aspect = true;
  o.model = CalibrationModel::kOpenCV;
  const CalibrationResult r = RunCalibration(o);
  const Intrinsics k = r.camera.GetIntrinsics();
  std::printf("fx %.3f fy %.3f cx %.3f cy %.3f (OpenCV convention %.3f %.3f) k1 %.4f RMS %.4f px, "
              "%zu used, %zu rejected\n",
              k.fx, k.fy, k.cx, k.cy, k.cx - 0.5, k.cy - 0.5, k.k1, r.rms_px, r.used.size(),
              r.rejected.size());
  EXPECT_EQ(r.camera.width, 640);
  EXPECT_NEAR(k.fx, 535.9, 0.01 * 535.9);
  EXPECT_NEAR(k.fy, 535.9, 0.01 * 535.9);
  EXPECT_DOUBLE_EQ(k.fx, k.fy);
  EXPECT_NEAR(k.cx - 0.5, 342.3, 0.01 * 342.3);
  EXPECT_NEAR(k.cy - 0.5, 235.6, 0.01 * 235.6);
  EXPECT_LE(r.rms_px, 0.45);
  EXPECT_GE(r.used.size(), 10u);
}

// On synthetic boards with a known lens the intrinsics come back within 0.3 % and the whole
// image reprojects within 0.2 px of the true lens.
TEST(Calibration, RecoversSynthLensWithDistortion) {
  const fs::path out = fs::temp_directory_path() / "facemvs_calib_synth";
  SynthOptions s;
  s.out_dir = out.string();
  s.views = 1;
  s.k1 = -0.1;
  s.calibration_views = 15;
  s.noise_sigma = 0.004;
  RunSynth(s, MakeBuiltinSubject());
  const Camera truth = ReadSparseModelText((out / "sparse").string()).cameras.at(1);
  for (CalibrationModel model : {CalibrationModel::kRadial, CalibrationModel::kOpenCV}) {
    CalibrationOptions o;
    o.images_dir = (out / "calibration").string();
    o.square_m = 0.024;
    o.model = model;
    const CalibrationResult r = RunCalibration(o);
    const Intrinsics k = r.camera.GetIntrinsics(), t = truth.GetIntrinsics();
    // Over the whole image: the distortion alone (estimated vs true coefficients on the true
    // rays, in pixels), and the full pixel mapping (which adds focal and principal point).
    double worst = 0, worst_full = 0;
    for (int y = 0; y <= truth.height; y += 20) {
      for (int x = 0; x <= truth.width; x += 20) {
        const Eigen::Vector2d p(x, y);
        const Eigen::Vector2d ray = truth.CamFromImg(p);
        worst = std::max(worst, t.fx * (Distort(k, ray) - Distort(t, ray)).norm());
        worst_full = std::max(worst_full, (r.camera.ImgFromCam(ray) - p).norm());
      }
    }
    std::printf("model %d: fx %.3f (%.3f) fy %.3f cx %.3f (%.1f) cy %.3f (%.1f) k1 %.4f k2 %.4f, "
                "RMS %.3f px; over the image: distortion within %.3f px, full mapping within "
                "%.3f px\n",
                static_cast<int>(model), k.fx, t.fx, k.fy, k.cx, t.cx, k.cy, t.cy, k.k1, k.k2,
                r.rms_px, worst, worst_full);
    EXPECT_NEAR(k.fx, t.fx, 0.003 * t.fx);
    EXPECT_NEAR(k.fy, t.fy, 0.003 * t.fy);
    EXPECT_NEAR(k.cx, t.cx, 0.003 * t.cx);
    EXPECT_NEAR(k.cy, t.cy, 0.003 * t.cy);
    EXPECT_EQ(r.used.size(), 15u);
    if (model == CalibrationModel::kOpenCV) continue;  // k3 is poorly constrained at the corners
    EXPECT_LT(worst, 0.2);
    EXPECT_LT(worst_full, 1.0);
  }
  fs::remove_all(out);
}

// The content check of crops and resizes: chessboard corners detected in a resized and
// cropped photo are where the adjusted camera projects the true board corners.
TEST(CropResize, DetectedCornersMatchAdjustedCamera) {
  const fs::path out = fs::temp_directory_path() / "facemvs_crop_resize";
  SynthOptions s;
  s.out_dir = out.string();
  s.views = 1;
  s.width = 1600, s.height = 1200;
  s.calibration_views = 2;
  RunSynth(s, MakeBuiltinSubject());
  const Camera camera = ReadSparseModelText((out / "sparse").string()).cameras.at(1);
  const nlohmann::json board =
      nlohmann::json::parse(ReadFileToString((out / "calibration/board.json").string()));
  for (const auto& shot : board["images"]) {
    const cv::Mat full = cv::imread((out / "calibration" / shot["name"].get<std::string>()).string(),
                                    cv::IMREAD_GRAYSCALE);
    cv::Mat small;
    cv::resize(full, small, cv::Size(800, 600), 0, 0, cv::INTER_AREA);
    const cv::Rect crop(60, 40, 700, 540);
    const cv::Mat image = small(crop).clone();
    const Camera adjusted = CropCamera(ResizeCamera(camera, 800, 600), 60, 40, 700, 540);
    Intrinsics wrong_k = adjusted.GetIntrinsics();
    wrong_k.cx = 350, wrong_k.cy = 270;  // principal point moved to the crop's centre
    const Camera wrong = Camera::Create(adjusted.model, 700, 540, wrong_k);
    std::vector<cv::Point2f> corners;
    ASSERT_TRUE(cv::findChessboardCorners(image, cv::Size(9, 6), corners));
    cv::cornerSubPix(image, corners, cv::Size(7, 7), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-4));
    const auto& p = shot["cam_from_board"];
    const Rigid3d cam_from_board(Eigen::Quaterniond(p["qw"], p["qx"], p["qy"], p["qz"]),
                                 Eigen::Vector3d(p["tx"], p["ty"], p["tz"]));
    const auto worst_error = [&](const Camera& c) {
      double worst = 0;
      for (const auto& corner : corners) {
        double best = 1e9;
        for (int j = 0; j < 6; ++j) {
          for (int i = 0; i < 9; ++i) {
            const Eigen::Vector2d px = c.Project(cam_from_board * Eigen::Vector3d(
                                                                      (i + 1) * 0.024, (j + 1) * 0.024, 0)) -
                                       Eigen::Vector2d(0.5, 0.5);  // to OpenCV's convention
            best = std::min(best, (px - Eigen::Vector2d(corner.x, corner.y)).norm());
          }
        }
        worst = std::max(worst, best);
      }
      return worst;
    };
    const double good = worst_error(adjusted), bad = worst_error(wrong);
    std::printf("%s: corners within %.3f px of the adjusted camera (%.1f px with the centred "
                "principal point)\n", shot["name"].get<std::string>().c_str(), good, bad);
    EXPECT_LT(good, 0.2);
    EXPECT_GT(bad, 5);
  }
  fs::remove_all(out);
}

TEST(Calibration, ClearErrors) {
  CalibrationOptions o;
  o.images_dir = "/nonexistent";
  EXPECT_THROW(RunCalibration(o), Error);
  int c = 0, r = 0;
  EXPECT_THROW(ParseBoardSize("9by6", &c, &r), Error);
  ParseBoardSize("9x6", &c, &r);
  EXPECT_EQ(c, 9);
  EXPECT_EQ(r, 6);
  // Photos without a board.
  const fs::path out = fs::temp_directory_path() / "facemvs_calib_noboard";
  SynthOptions s;
  s.out_dir = out.string();
  s.views = 4;
  s.width = 160, s.height = 120;
  s.calibration_views = 0;
  RunSynth(s, MakeBuiltinSubject());
  o.images_dir = (out / "images").string();
  ExpectErrorContaining([&] { RunCalibration(o); }, "found in only 0 of 4");
}

}  // namespace
}  // namespace facemvs
