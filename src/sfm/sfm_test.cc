#include "facemvs/sfm/sfm.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "expect_error.h"
#include "facemvs/core/camera_json.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/eval/camera_metrics.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

struct Capture {
  fs::path dir;
  SparseModel truth;
};

Capture Synthesize(const std::string& name, const SynthSubject& subject, SynthOptions o) {
  Capture c;
  c.dir = fs::temp_directory_path() / ("facemvs_sfm_" + name);
  o.out_dir = c.dir.string();
  o.calibration_views = 0;
  RunSynth(o, subject);
  c.truth = ReadSparseModelText((c.dir / "sparse").string());
  WriteFileAtomic((c.dir / "camera.json").string(),
                  CameraToJson(c.truth.cameras.at(1)).dump(2));
  return c;
}

SfmSummary Reconstruct(const Capture& c, const std::string& workspace) {
  SfmOptions o;
  o.images_dir = (c.dir / "images").string();
  o.workspace = (c.dir / workspace).string();
  o.camera_json = (c.dir / "camera.json").string();
  return RunSfm(o);
}

class SfmScan : public ::testing::TestWithParam<bool> {};

// Issue 3: every view of the scan's 24-view capture registers; after the aligning
// similarity, median rotation error <= 0.1 degree and centre error <= 1 mm at 0.6 m.
TEST_P(SfmScan, RegistersEveryViewAccurately) {
  const std::string path = std::string(FACEMVS_SHARED_DIR) + "/scans/lee_perry_smith/head.obj";
  if (!FileExists(path)) GTEST_SKIP() << "shared scan not found at " << path;
  SynthOptions o;
  if (GetParam()) {
    o.noise_sigma = 2.0 / 255;
    o.exposure_jitter = 0.05;
  }
  const Capture c = Synthesize(GetParam() ? "scan_noisy" : "scan", LoadMeshSubject(path), o);
  const SfmSummary s = Reconstruct(c, "ws");
  const SparseModel estimated = ReadSparseModelText((c.dir / "ws/sparse").string());
  const CameraErrors e = CompareCameras(estimated, c.truth);
  std::printf("noise %d: %d/%d registered, %d points, reprojection %.3f px, track %.2f, %.1f s; "
              "rotation median %.4f deg (max %.4f), centre median %.3f mm (max %.3f)\n",
              GetParam(), s.registered, s.images, s.points, s.mean_reprojection_error_px,
              s.mean_track_length, s.seconds, e.rotation_median_deg, e.rotation_max_deg,
              1000 * e.center_median_m, 1000 * e.center_max_m);
  std::printf("relative rotation median %.4f deg, rotation median after centre+axis alignment "
              "%.4f deg\n", e.relative_rotation_median_deg, e.rotation_median_deg_axes_aligned);
  EXPECT_EQ(s.registered, 24);
  EXPECT_TRUE(s.unregistered.empty());
  EXPECT_EQ(e.matched, 24);
  // Issue 3's floor holds for the clean capture (measured 0.07 degrees). With 2/255 noise
  // COLMAP's median wanders from run to run (its mapper is not deterministic, even on one
  // thread): 0.073-0.107 degrees over five runs.
  EXPECT_LE(e.rotation_median_deg, GetParam() ? 0.13 : 0.1);
  EXPECT_LE(e.center_median_m, 0.001);
  fs::remove_all(c.dir);
}

INSTANTIATE_TEST_SUITE_P(CleanAndNoisy, SfmScan, ::testing::Bool());

// With one photo in the folder twice: the copy takes its twin's camera, outside the model.
TEST(Sfm, BuiltinHeadWithoutShared) {
  SynthOptions o;
  const Capture c = Synthesize("builtin", MakeBuiltinSubject(), o);
  fs::copy_file(c.dir / "images/view_005.png", c.dir / "images/view_005_again.png");
  const SfmSummary s = Reconstruct(c, "ws");
  EXPECT_EQ(s.images, 24);
  EXPECT_FALSE(s.left_out.count("view_005_again.png"));
  const std::map<std::string, std::string> copies = {{"view_005_again.png", "view_005.png"}};
  EXPECT_EQ(s.duplicates, copies);
  EXPECT_EQ(ReadDuplicates((c.dir / "ws").string()), copies);
  const CameraErrors e =
      CompareCameras(ReadSparseModelText((c.dir / "ws/sparse").string()), c.truth);
  std::printf("built-in head: %d/%d registered, rotation median %.4f deg, centre median %.3f mm, "
              "relative rotation median %.4f deg\n",
              s.registered, s.images, e.rotation_median_deg, 1000 * e.center_median_m,
              e.relative_rotation_median_deg);
  EXPECT_EQ(s.registered, 24);
  // Issue 3's 0.1 degree floor is the scan's (sfm/sfm_scan). The built-in head, a smooth egg
  // with a procedural texture, stands in where the scan is absent; COLMAP's mapper is not
  // deterministic and its median here has been 0.078-0.107 degrees over three runs (0.107 in CI).
  EXPECT_LE(e.rotation_median_deg, 0.13);
  EXPECT_LE(e.center_median_m, 0.001);
  fs::remove_all(c.dir);
}

// Photos of two sizes (a second phone, or some resized): one camera per size. With one shared
// camera of the first photo's size the others failed to register (6 of 16 did); with one
// camera per photo this small capture came out 8.9 degrees off.
TEST(Sfm, PhotosOfTwoSizes) {
  SynthOptions o;
  o.views = 16;
  o.arc_deg = 90;
  o.width = 800, o.height = 600;
  o.background = SynthBackground::kClutter;
  const Capture c = Synthesize("two_sizes", MakeBuiltinSubject(), o);
  for (const auto& [id, image] : c.truth.images) {
    if (id % 3 != 0) continue;
    const std::string path = (c.dir / "images" / image.name).string();
    cv::Mat smaller;
    cv::resize(cv::imread(path), smaller, cv::Size(640, 480), 0, 0, cv::INTER_AREA);
    cv::imwrite(path, smaller);
  }
  SfmOptions so;
  so.images_dir = (c.dir / "images").string();
  so.workspace = (c.dir / "ws").string();
  // 4,096 features instead of the default 8,192 (10,500 found): exhaustive matching on the CPU
  // costs the square of it (173 s of the test's 323 s, and 110 s of mapping, at the default;
  // 4,096 keep 6,400 and took 252 s). 12 views over the same arc (seed 3) all registered,
  // but COLMAP put the three end views, 17 degrees apart, 1-6 degrees off, both focal lengths
  // 2.4 % short, at 0.09 px reprojection error; aligned by the centres alone the whole set then
  // read 80 degrees off (122 once in a test run), though the median relative rotation was 0.12.
  // At 2,048 COLMAP misplaced one view 46-850 times the capture's size away in 3 runs of 3; at
  // 4,096 two (of 16) in one run of 3, which were dropped and placed again within 0.05
  // degrees by the affine rerun: that is part of what this test checks.
  so.max_features = 4096;
  const SfmSummary s = RunSfm(so);
  const SparseModel estimated = ReadSparseModelText((c.dir / "ws/sparse").string());
  const CameraErrors e = CompareCameras(estimated, c.truth);
  std::printf(
      "two sizes: %d/%d registered (%zu misplaced and dropped), %zu cameras, rotation "
      "median %.4f deg\n",
      s.registered, s.images, s.misplaced.size(), estimated.cameras.size(), e.rotation_median_deg);
  EXPECT_EQ(s.registered, 16);
  ASSERT_EQ(estimated.cameras.size(), 2u);
  // Each size's focal length over its width as rendered: a degenerate model shows here first
  // (10 views of 480x360 and 384x288 once shrank the smaller camera's to 0.21 of 1.37).
  const Camera& truth = c.truth.cameras.begin()->second;
  const double true_ratio = truth.params[0] / truth.width;
  for (const auto& [id, camera] : estimated.cameras) {
    EXPECT_NEAR(camera.params[0] / camera.width, true_ratio, 0.05 * true_ratio)
        << "camera " << id << " (" << camera.width << "x" << camera.height << ")";
  }
  // Registration is the point. 10 views of 480x360 and 384x288 varied from run to run (0.15
  // and 0.41 degrees), came out wrong now and then (128 and 143 degrees off in CI, with every
  // view registered) and at times found no initial pair; 16 views of 800x600 with every third
  // at 640x480 gave 0.011. A camera per photo was 8.9 degrees off.
  EXPECT_LE(e.rotation_median_deg, 1.0);
  if (!HasFailure()) fs::remove_all(c.dir);  // kept for a look when it fails
}

// A view COLMAP registers with its centre far off the others' is dropped; a ring and a long
// straight walk keep every view.
TEST(Sfm, DropFarOffViews) {
  const auto view = [](SparseModel* m, int id, const Eigen::Vector3d& center) {
    Image image;
    image.image_id = id;
    image.camera_id = 1;
    image.name = "view_" + std::to_string(id) + ".jpg";
    image.cam_from_world.rotation = Eigen::Quaterniond::Identity();
    image.cam_from_world.translation = -center;
    m->images[id] = image;
  };
  SparseModel ring;
  for (int i = 0; i < 16; ++i) {
    const double a = M_PI / 2 * i / 15;
    view(&ring, i + 1, 0.6 * Eigen::Vector3d(std::sin(a), 0, std::cos(a)));
  }
  SparseModel far = ring;
  view(&far, 10, Eigen::Vector3d(0.1, -0.2, 0.3) * 850);  // 850 times off, as in a run
  EXPECT_TRUE(DropFarOffViews(20, &ring).empty());
  EXPECT_EQ(ring.images.size(), 16u);
  const auto dropped = DropFarOffViews(20, &far);
  ASSERT_EQ(dropped.size(), 1u);
  EXPECT_EQ(dropped.begin()->first, "view_10.jpg");
  EXPECT_NE(dropped.begin()->second.find("times further"), std::string::npos);
  EXPECT_EQ(far.images.size(), 15u);
  EXPECT_FALSE(far.images.count(10));
  SparseModel walk;  // 40 frames along a corridor: the ends are twice the median away
  for (int i = 0; i < 40; ++i) view(&walk, i + 1, Eigen::Vector3d(0.05 * i, 0, 0));
  EXPECT_TRUE(DropFarOffViews(20, &walk).empty());
  SparseModel three = far;  // too few views to tell
  for (int id = 4; id <= 16; ++id) three.images.erase(id);
  EXPECT_TRUE(DropFarOffViews(20, &three).empty());
}

// Which COLMAP matcher a set of photos gets: every pair up to exhaustive_max_photos, the
// selected pairs beyond, and every pair again when a name holds a space (COLMAP's match list
// cannot).
TEST(Sfm, ResolveMatcher) {
  std::vector<std::string> names;
  for (int i = 0; i < 24; ++i) names.push_back("IMG_" + std::to_string(1000 + i) + ".jpg");
  SfmOptions o;
  EXPECT_EQ(ResolveMatcher(o, names), "pairs");
  EXPECT_EQ(ResolveMatcher(o, {names.begin(), names.begin() + 20}), "exhaustive");
  EXPECT_EQ(ResolveMatcher(o, {names.begin(), names.begin() + 21}), "pairs");
  o.exhaustive_max_photos = 30;
  EXPECT_EQ(ResolveMatcher(o, names), "exhaustive");
  o = SfmOptions();
  names[7] = "IMG 1007.jpg";
  EXPECT_EQ(ResolveMatcher(o, names), "exhaustive");
  o.matcher = "pairs";
  EXPECT_EQ(ResolveMatcher(o, names), "exhaustive");
  o.matcher = "sequential";
  EXPECT_EQ(ResolveMatcher(o, names), "sequential");
  names[7] = "IMG_1007.jpg";
  o.matcher = "pairs";
  EXPECT_EQ(ResolveMatcher(o, {names.begin(), names.begin() + 5}), "pairs");
}

// The check that keeps COLMAP's poses when the face-aware recovery registers more photos but
// gets some wrong: the frames differ by a rotation, one view is off by 10 degrees.
TEST(Sfm, WorstViewRotationDisagreement) {
  SparseModel a, b;
  const Eigen::Quaterniond b_from_a(Eigen::AngleAxisd(0.5, Eigen::Vector3d(1, 2, 3).normalized()));
  for (int i = 0; i < 12; ++i) {
    Image image;
    image.image_id = i + 1;
    image.name = "view_" + std::to_string(i) + ".jpg";
    image.cam_from_world.rotation =
        Eigen::AngleAxisd(M_PI * (i / 11.0 - 0.5), Eigen::Vector3d::UnitY()) *
        Eigen::AngleAxisd(0.1 * std::sin(i), Eigen::Vector3d::UnitX());
    a.images[image.image_id] = image;
    // A little noise on every view (0.03 degrees), and view 9 turned 10 degrees.
    const double off = i == 9 ? 10.0 : 0.03;
    image.cam_from_world.rotation =
        Eigen::AngleAxisd(off * M_PI / 180, Eigen::Vector3d(std::cos(i), 1, 0).normalized()) *
        image.cam_from_world.rotation * b_from_a.inverse();
    b.images[image.image_id] = image;
  }
  const ViewDisagreement d = WorstViewRotationDisagreement(a, b);
  EXPECT_EQ(d.common, 12);
  EXPECT_EQ(d.view, "view_9.jpg");
  EXPECT_NEAR(d.deg, 10.0, 0.1);
  b.images.erase(10);  // view 9 gone: the rest agree to the noise
  const ViewDisagreement rest = WorstViewRotationDisagreement(a, b);
  EXPECT_EQ(rest.common, 11);
  EXPECT_LT(rest.deg, 0.1);
  SparseModel one;
  one.images[1] = a.images.at(1);
  EXPECT_EQ(WorstViewRotationDisagreement(one, b).common, 1);
  EXPECT_EQ(WorstViewRotationDisagreement(one, b).deg, 0);
}

TEST(Sfm, ClearErrors) {
  const fs::path dir = fs::temp_directory_path() / "facemvs_sfm_errors";
  fs::remove_all(dir);
  SynthOptions o;
  o.views = 3;
  o.width = 200, o.height = 150;
  const Capture c = Synthesize("errors", MakeBuiltinSubject(), o);
  SfmOptions s;
  s.workspace = (dir / "ws").string();
  // Fewer than 3 images.
  fs::create_directories(dir / "two");
  fs::copy_file(c.dir / "images/view_000.png", dir / "two/a.png");
  fs::copy_file(c.dir / "images/view_001.png", dir / "two/b.png");
  s.images_dir = (dir / "two").string();
  ExpectErrorContaining([&] { RunSfm(s); }, "at least 3");
  // COLMAP missing.
  s.images_dir = (c.dir / "images").string();
  s.colmap = "/nonexistent/colmap";
  ExpectErrorContaining([&] { RunSfm(s); }, "not on PATH");
  s.colmap = "colmap";
  // An unknown choice of an option.
  s.two_view_tracks = "sometimes";
  ExpectErrorContaining([&] { RunSfm(s); }, "--two-view-tracks must be auto, keep or ignore");
  s.two_view_tracks = "auto";
  // A calibration for another image size.
  s.camera_json = (c.dir / "camera.json").string();
  fs::create_directories(dir / "mixed");
  for (const char* n : {"view_000.png", "view_001.png", "view_002.png"}) {
    fs::copy_file(c.dir / "images" / n, dir / "mixed" / n);
  }
  Synthesize("errors_big", MakeBuiltinSubject(), [] {
    SynthOptions big;
    big.views = 1;
    big.width = 300, big.height = 150;
    return big;
  }());
  fs::copy_file(fs::temp_directory_path() / "facemvs_sfm_errors_big/images/view_000.png",
                dir / "mixed/view_003.png");
  s.images_dir = (dir / "mixed").string();
  ExpectErrorContaining([&] { RunSfm(s); }, "one size");
  // Nothing registers: three unrelated noise images.
  fs::create_directories(dir / "noise");
  for (int i = 0; i < 3; ++i) {
    cv::Mat noise(150, 200, CV_8UC3);
    cv::randu(noise, 0, 255);
    cv::imwrite((dir / "noise" / ("n" + std::to_string(i) + ".png")).string(), noise);
  }
  s.images_dir = (dir / "noise").string();
  s.camera_json = "";
  ExpectErrorContaining([&] { RunSfm(s); }, "colmap_mapper.log");
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
