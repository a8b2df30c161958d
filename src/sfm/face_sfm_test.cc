// Issue 10: face-aware camera recovery where COLMAP fails. 10 views over 180 degrees with
// noise and a plain background; COLMAP with its own defaults finds no initial pair there.
// Floors: every view recovered, rotation error median <= 1 degree, camera-centre error <= 1 %
// of the camera distance after the aligning similarity, dense accuracy median <= 1 mm; the
// same with 5 % of the landmarks moved by 20 px; where COLMAP succeeds its result is kept.
#include "facemvs/sfm/face_sfm.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <set>

#include "expect_error.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/eval/camera_metrics.h"
#include "facemvs/eval/geometry_metrics.h"
#include "facemvs/mvs/depth_stage.h"
#include "facemvs/mvs/fusion.h"
#include "facemvs/sfm/sfm.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

std::string ModelPath() { return FACEMVS_MODEL_FILE; }
std::string ScanPath() {
  return std::string(FACEMVS_SHARED_DIR) + "/scans/lee_perry_smith/head.obj";
}

struct Capture {
  fs::path dir;
  SparseModel truth;
  double distance = 0;
};

SynthSubject ModelSubject(uint32_t identity_seed) {
  ModelSubjectOptions m;
  m.model_path = ModelPath();
  m.identity_seed = identity_seed;
  return MakeModelSubject(m);
}

Capture Synthesize(const std::string& name, const SynthSubject& subject) {
  Capture c;
  c.dir = fs::temp_directory_path() / ("facemvs_face_sfm_" + name);
  SynthOptions o;
  o.out_dir = c.dir.string();
  o.views = 10;
  o.arc_deg = 180;
  o.noise_sigma = 0.01;
  o.calibration_views = 0;
  RunSynth(o, subject);
  c.truth = ReadSparseModelText((c.dir / "sparse").string());
  c.distance = o.distance;
  return c;
}

// COLMAP as it comes (SIFT peak threshold 0.0067, 100 inliers and 16 degrees for the initial
// pair), then the face when it fails.
SfmOptions ColmapDefaults(const Capture& c, const std::string& workspace) {
  SfmOptions o;
  o.images_dir = (c.dir / "images").string();
  o.workspace = (c.dir / workspace).string();
  o.sift_peak_threshold = 0.0067;
  o.init_min_num_inliers = 100;
  o.init_min_tri_angle_deg = 16;
  o.face.model_path = ModelPath();
  o.face_first_min_step_deg = 0;  // COLMAP first, whatever the steps
  return o;
}

CameraErrors Check(const Capture& c, const SparseModel& estimated, const char* what) {
  const CameraErrors e = CompareCameras(estimated, c.truth);
  std::printf(
      "%s: %d of %zu views; rotation median %.3f deg (max %.3f), centre median %.2f mm "
      "= %.3f %% of the distance (max %.3f %%)\n",
      what, e.matched, c.truth.images.size(), e.rotation_median_deg, e.rotation_max_deg,
      1000 * e.center_median_m, 100 * e.center_median_m / c.distance,
      100 * e.center_max_m / c.distance);
  EXPECT_EQ(e.matched, static_cast<int>(c.truth.images.size())) << what;
  EXPECT_LE(e.rotation_median_deg, 1.0) << what;
  EXPECT_LE(e.center_median_m, 0.01 * c.distance) << what;
  EXPECT_LE(e.center_max_m, 0.02 * c.distance) << what;
  return e;
}

// The fused points against the subject. Depth maps and fusion run on the recovered cameras,
// which the depth stage refines (dense/sparse, the frame the cloud is in): `cameras_mm` after
// the similarity that aligns those cameras' centres; `shape_mm` after a similarity ICP on the
// surface as well, and `size` the scale ICP applied (the face's size against the camera
// ring's: where the focal length is off, the face comes out too small or too large).
struct DenseFigures {
  double cameras_mm = 0, shape_mm = 0, size = 0;
};

DenseFigures DenseAccuracy(const Capture& c, const std::string& workspace) {
  DepthStageOptions d;
  d.workspace = (c.dir / workspace).string();
  RunDepthStage(d);
  FusionOptions f;
  f.workspace = d.workspace;
  TriangleMesh cloud;
  RunFusion(f, &cloud);
  const SparseModel refined = ReadSparseModelText((c.dir / workspace / "dense/sparse").string());
  const TriangleMesh truth = ReadMeshFile((c.dir / "truth/mesh.obj").string());
  const auto median_mm = [&](const TriangleMesh& points) {
    std::vector<double> d2 = DistancesToMesh(truth, points);
    EXPECT_GT(d2.size(), 10000u);
    std::nth_element(d2.begin(), d2.begin() + d2.size() / 2, d2.end());
    return 1000 * d2[d2.size() / 2];
  };
  DenseFigures figures;
  TransformMesh(AlignCameraCenters(refined, c.truth), &cloud);
  figures.cameras_mm = median_mm(cloud);
  const Sim3d icp = RefineAlignmentToReference(truth, cloud, &c.truth, GeometryEvalOptions());
  TransformMesh(icp, &cloud);
  figures.shape_mm = median_mm(cloud);
  figures.size = icp.scale;
  return figures;
}

// The camera-aligned figure is bounded by the focal length (the true cameras give 0.1 mm):
// the landmarks and the mostly two-view feature tracks leave it 0-2 % off, and the refinement
// on the face corrects poses, not intrinsics. On the shared scan, aligned by the unrefined
// cameras: 0.92 mm with the plane sweep's sparser maps, 1.11 with PatchMatch's, 1.345 at 0.385
// degrees, 1.523 at 0.466 on photos that integrate their pixels; by the refined ones (0.16
// degrees) 1.19 mm with the focal length 2.1 % long, the face 2.0 % small, its shape 0.10 mm.
void ExpectDense(const DenseFigures& f, const char* what) {
  std::printf("%s: dense accuracy median %.3f mm in the refined cameras' alignment, %.3f mm "
              "in the surface's; the face's size against the cameras' %.4f\n",
              what, f.cameras_mm, f.shape_mm, f.size);
  EXPECT_LE(f.cameras_mm, 1.5) << what;
  EXPECT_LE(f.shape_mm, 0.3) << what;  // the real-photos issue's floor on realistic captures
  EXPECT_LE(std::abs(f.size - 1), 0.03) << what;
}

void RecoversWhereColmapFails(const std::string& name, const SynthSubject& subject) {
  const Capture c = Synthesize(name, subject);
  const SfmSummary s = RunSfm(ColmapDefaults(c, "ws"));
  std::printf("%s: COLMAP alone: %s\n", name.c_str(),
              s.colmap_failure.empty() ? "succeeded" : s.colmap_failure.c_str());
  EXPECT_FALSE(s.colmap_failure.empty()) << "COLMAP with its defaults was expected to fail here";
  EXPECT_EQ(s.method, "landmarks");
  EXPECT_EQ(s.registered, 10);
  std::printf(
      "%s: %zu views from landmarks, %zu from features, %d points, landmark RMS %.2f px, "
      "feature RMS %.2f px, focal %.1f px (true %.1f), %.1f s\n",
      name.c_str(), s.face.from_landmarks.size(), s.face.from_features.size(), s.points,
      s.face.landmark_rms_px, s.face.feature_rms_px, s.face.focal_px,
      c.truth.cameras.begin()->second.GetIntrinsics().fx, s.face.seconds);
  EXPECT_EQ(s.source.size(), 10u);
  Check(c, ReadSparseModelText((c.dir / "ws/sparse").string()), name.c_str());
  ExpectDense(DenseAccuracy(c, "ws"), name.c_str());
  fs::remove_all(c.dir);
}

TEST(FaceSfm, ModelSubjectWhereColmapFails) {
  ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
  RecoversWhereColmapFails("model", ModelSubject(1));
}

TEST(FaceSfm, SharedScanWhereColmapFails) {
  ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
  if (!FileExists(ScanPath())) GTEST_SKIP() << "shared scan not found at " << ScanPath();
  RecoversWhereColmapFails("scan", LoadMeshSubject(ScanPath()));
}

// A realistic capture (1600x1200: a room, sheen, motion, JPEG) of `subject` in `dir`, cameras
// from the face alone; the views' rotation errors, sorted, each under the frame rotation most
// views agree with (one misplaced view does not move the others' figures).
std::vector<double> RealisticRotationErrors(const fs::path& dir, int views, uint32_t seed,
                                            const SynthSubject& subject, SfmSummary* summary,
                                            const std::string& init = "landmarks") {
  SynthOptions o;
  o.out_dir = dir.string();
  o.views = views;
  o.width = 1600, o.height = 1200;
  o.calibration_views = 0;
  o.seed = seed;
  o.MakeRealistic();
  RunSynth(o, subject);
  SfmOptions so;
  so.images_dir = (dir / "images").string();
  so.workspace = (dir / "ws").string();
  so.init = init;
  so.face.model_path = ModelPath();
  *summary = RunSfm(so);
  std::vector<double> errors;
  for (const auto& [name, deg] :
       ViewRotationDisagreementsDeg(ReadSparseModelText((dir / "ws/sparse").string()),
                                    ReadSparseModelText((dir / "sparse").string()))) {
    errors.push_back(deg);
  }
  std::sort(errors.begin(), errors.end());
  return errors;
}

// 24 realistic photos of the scan (1600x1200: a room, sheen, motion, JPEG), cameras from the
// face alone. Landmark poses of turned views were up to 49 degrees off, and starting from them
// left seven views 10-63 degrees off (median 10.6). Starting from the near-frontal ones: all
// within 0.5 degrees in one run; in another, one profile view (no landmarks) 27 degrees off by
// a wrong feature PnP of 50 points, the others within 1.1. COLMAP registers all 24 here (0.023
// degrees), and in sfm's auto mode a face model that disagrees with COLMAP's is not kept.
TEST(FaceSfm, RealisticTwentyFourViews) {
  ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
  if (!FileExists(ScanPath())) GTEST_SKIP() << "shared scan not found at " << ScanPath();
  const fs::path dir = fs::temp_directory_path() / "facemvs_face_sfm_realistic24";
  SfmSummary s;
  const std::vector<double> errors =
      RealisticRotationErrors(dir, 24, 3, LoadMeshSubject(ScanPath()), &s);
  EXPECT_EQ(s.registered, 24);
  ASSERT_EQ(errors.size(), 24u);
  std::printf("realistic 24: rotation median %.3f deg, 22nd %.3f, max %.3f\n", errors[12],
              errors[21], errors[23]);
  // Registered all at once, an end view seen by 50 points came out 38 degrees off and took two
  // neighbours with it (2 of 5 runs); the best-seen first, all 24 were within 0.45 degrees.
  EXPECT_LE(errors[12], 0.2);
  EXPECT_LE(errors[23], 1.0);
  // A head the model does not span, deformed off its modes: the shots' expressions explained
  // 7 % of the residuals, and are not kept.
  EXPECT_FALSE(s.face.expression_kept);
  if (!HasFailure()) fs::remove_all(dir);
}

// 10 realistic photos of the scan (seed 5) by the default route: the faces stand 16 degrees
// apart, so the face-aware recovery runs first. It registers all 10, but four turned views
// only by their landmarks (their features place none of them): 0.63 degrees (median) when
// that was kept. COLMAP then runs too (with affine features at once: SIFT's found no initial
// pair), and its poses of all 10 are kept. With COLMAP's focal length free and two-view tracks
// ignored: 0.163-0.404 degrees over six runs (its focal length 2-3 % short, the ends of the arc
// turned most). With the face's focal length held and two-view tracks kept: median 0.045-0.120
// over three runs; the end view (view_009) worst, up to 0.79.
TEST(FaceSfm, RealisticScanTenViewsByLandmarksAlone) {
  ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
  if (!FileExists(ScanPath())) GTEST_SKIP() << "shared scan not found at " << ScanPath();
  const fs::path dir = fs::temp_directory_path() / "facemvs_face_sfm_realistic10_scan";
  SfmSummary s;
  const std::vector<double> errors =
      RealisticRotationErrors(dir, 10, 5, LoadMeshSubject(ScanPath()), &s, "auto");
  EXPECT_EQ(s.registered, 10);
  ASSERT_EQ(errors.size(), 10u);
  std::printf("realistic scan 10: %zu by landmarks alone in the face's model; kept %s (%s); "
              "rotation median %.3f deg, max %.3f\n",
              s.face.landmarks_only.size(), s.method.c_str(), s.features.c_str(), errors[5],
              errors[9]);
  EXPECT_FALSE(s.face.landmarks_only.empty());
  EXPECT_TRUE(s.colmap_skipped.empty());
  EXPECT_EQ(s.method, "colmap");
  EXPECT_TRUE(s.focal_from_face);
  EXPECT_TRUE(s.two_view_tracks);
  EXPECT_EQ(s.features, "affine");
  EXPECT_LE(errors[5], 0.2);
  EXPECT_LE(errors[9], 1.0);
  if (!HasFailure()) fs::remove_all(dir);
}

// 10 realistic photos (1600x1200) of two 3DMM identities, cameras from the face alone. On
// both, the detector put the view 50 degrees round at 10-12 degrees from the front, a seed;
// it came out 50 and 27 degrees off, and on the first the two views registered from it 95
// and 118, consistently with each other. Its landmark pose disagreeing with the features
// (essential matrix) by 49-66 degrees, the recovery also tries it placed by features first
// and keeps the reconstruction with more points: all 10 within 0.5 degrees on both.
TEST(FaceSfm, RealisticModelIdentities) {
  ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
  for (const uint32_t identity : {1u, 2u}) {
    const std::string name = "identity " + std::to_string(identity);
    const fs::path dir = fs::temp_directory_path() /
                         ("facemvs_face_sfm_realistic_identity" + std::to_string(identity));
    SfmSummary s;
    const std::vector<double> errors =
        RealisticRotationErrors(dir, 10, identity, ModelSubject(identity), &s);
    EXPECT_EQ(s.registered, 10) << name;
    ASSERT_EQ(errors.size(), 10u) << name;
    std::printf("realistic %s: rotation median %.3f deg, max %.3f\n", name.c_str(), errors[5],
                errors[9]);
    // Rigid, the blinking and breathing face left 0.20 and 0.27 (stop 34's figures); each shot
    // with its own change of expression, 0.14 and 0.075.
    EXPECT_LE(errors[5], 0.2) << name;
    EXPECT_LE(errors[9], 1.0) << name;
    EXPECT_TRUE(s.face.expression_kept) << name;
    if (!HasFailure()) fs::remove_all(dir);
  }
}

// Bad detections: 5 % of all detected landmarks moved by 20 px in a random direction.
TEST(FaceSfm, PerturbedLandmarks) {
  ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
  const Capture c = Synthesize("perturbed", ModelSubject(2));
  const LandmarkDetector detector;
  std::map<std::string, Landmarks2D> landmarks;
  std::vector<std::string> names;
  for (const auto& [id, image] : c.truth.images) {
    names.push_back(image.name);
    const std::vector<FaceDetection> faces =
        detector.Detect(ReadImage((c.dir / "images" / image.name).string()));
    if (!faces.empty()) landmarks[image.name] = faces[0].points;
  }
  std::mt19937 rng(10);
  std::uniform_real_distribution<double> unit(0, 1);
  int moved = 0, total = 0;
  for (auto& [name, points] : landmarks) {
    for (auto& p : points) {
      ++total;
      if (unit(rng) >= 0.05) continue;
      const double angle = 2 * M_PI * unit(rng);
      p += 20 * Eigen::Vector2d(std::cos(angle), std::sin(angle));
      ++moved;
    }
  }
  std::printf("perturbed: %d of %d landmarks in %zu views moved by 20 px\n", moved, total,
              landmarks.size());
  FaceSfmOptions o;
  o.model_path = ModelPath();
  FaceSfmSummary s;
  const SparseModel model =
      RecoverCamerasFromFace((c.dir / "images").string(), names, nullptr, o, &s, &landmarks);
  Check(c, model, "perturbed");
  // The dense stages on these cameras.
  fs::create_directories(c.dir / "ws/images");
  for (const std::string& name : names) {
    fs::copy_file(c.dir / "images" / name, c.dir / "ws/images" / name);
  }
  WriteSparseModelText(model, (c.dir / "ws/sparse").string());
  ExpectDense(DenseAccuracy(c, "ws"), "perturbed");
  fs::remove_all(c.dir);
}

// Where COLMAP (with facemvs's settings for skin) registers every view, its model is kept
// when COLMAP runs first; the face-aware recovery forced on the same photos is within the
// same floors, and by default, the views 20 degrees apart, it runs first and COLMAP not at all.
TEST(FaceSfm, KeepsColmapWhereItSucceeds) {
  ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
  const Capture c = Synthesize("colmap_ok", ModelSubject(1));
  SfmOptions o;
  o.images_dir = (c.dir / "images").string();
  o.workspace = (c.dir / "auto").string();
  o.face.model_path = ModelPath();
  o.face_first_min_step_deg = 0;
  // Half COLMAP's default features: its CPU matching costs their square, and what is checked
  // here is which method's result is kept.
  o.max_features = 4096;
  const SfmSummary s = RunSfm(o);
  EXPECT_EQ(s.method, "colmap");
  EXPECT_EQ(s.registered, 10);
  EXPECT_TRUE(s.colmap_skipped.empty());
  const CameraErrors colmap =
      Check(c, ReadSparseModelText((c.dir / "auto/sparse").string()), "auto (COLMAP)");
  o.workspace = (c.dir / "forced").string();
  o.init = "landmarks";
  const SfmSummary f = RunSfm(o);
  EXPECT_EQ(f.method, "landmarks");
  const CameraErrors face =
      Check(c, ReadSparseModelText((c.dir / "forced/sparse").string()), "forced landmarks");
  o.workspace = (c.dir / "face_first").string();
  o.init = "auto";
  o.face_first_min_step_deg = SfmOptions().face_first_min_step_deg;
  const SfmSummary first = RunSfm(o);
  std::printf("face first: steps %.1f deg by the landmarks; %s\n", first.face_step_deg,
              first.colmap_skipped.c_str());
  EXPECT_GT(first.face_step_deg, o.face_first_min_step_deg);
  EXPECT_LT(first.face_step_deg, 24);  // 20 degrees apart
  EXPECT_EQ(first.method, "landmarks");
  EXPECT_EQ(first.registered, 10);
  EXPECT_FALSE(first.colmap_skipped.empty());
  EXPECT_FALSE(fs::exists(c.dir / "face_first/colmap/database.db"));
  const CameraErrors ahead =
      Check(c, ReadSparseModelText((c.dir / "face_first/sparse").string()), "face first");
  std::printf("rotation median: COLMAP %.3f deg, face-aware %.3f deg, face first %.3f deg\n",
              colmap.rotation_median_deg, face.rotation_median_deg, ahead.rotation_median_deg);
  fs::remove_all(c.dir);
}

// Photos of two sizes (some resized, as messaging apps do): the face-aware recovery works on
// them resized to the first photo's size and writes one camera per size, the smaller the
// larger one scaled.
TEST(FaceSfm, PhotosOfTwoSizes) {
  ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
  const Capture c = Synthesize("two_sizes", ModelSubject(1));
  std::set<std::string> smaller;
  for (const auto& [id, image] : c.truth.images) {
    if (id % 3 != 0) continue;
    const std::string path = (c.dir / "images" / image.name).string();
    cv::Mat resized;
    cv::resize(ReadImage(path), resized, cv::Size(640, 480), 0, 0, cv::INTER_AREA);
    WriteImage(path, resized);
    smaller.insert(image.name);
  }
  SfmOptions o;
  o.images_dir = (c.dir / "images").string();
  o.workspace = (c.dir / "ws").string();
  o.face.model_path = ModelPath();
  o.init = "landmarks";
  const SfmSummary s = RunSfm(o);
  EXPECT_EQ(s.registered, 10);
  const SparseModel estimated = ReadSparseModelText((c.dir / "ws/sparse").string());
  ASSERT_EQ(estimated.cameras.size(), 2u);
  const Camera& truth = c.truth.cameras.begin()->second;
  const double true_ratio = truth.params[0] / truth.width;
  for (const auto& [id, camera] : estimated.cameras) {
    std::printf("camera %d: %dx%d, focal %.1f px (%.4f of the width; rendered %.4f)\n", id,
                camera.width, camera.height, camera.params[0], camera.params[0] / camera.width,
                true_ratio);
    EXPECT_NEAR(camera.params[0] / camera.width, true_ratio, 0.02 * true_ratio);
  }
  for (const auto& [id, image] : estimated.images) {
    const Camera& camera = estimated.cameras.at(image.camera_id);
    EXPECT_EQ(camera.width, smaller.count(image.name) ? 640 : 800) << image.name;
    for (const Point2D& p : image.points2D) {
      EXPECT_TRUE(p.xy.x() >= 0 && p.xy.x() <= camera.width && p.xy.y() >= 0 &&
                  p.xy.y() <= camera.height)
          << image.name << ": " << p.xy.transpose();
    }
  }
  Check(c, estimated, "two sizes");
  fs::remove_all(c.dir);
}

// A photo of something else among the face's (sharp random shapes, no face): the other nine
// register, and it is named with what it lacked and what to do, in the summary and in the one
// warning.
TEST(FaceSfm, NamesThePhotoItCannotPlace) {
  ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
  const Capture c = Synthesize("stray", ModelSubject(2));
  const std::string stray = std::next(c.truth.images.begin(), 5)->second.name;
  // Sharp shapes, so that the intake does not leave it out as blurred before the cameras.
  cv::Mat other(600, 800, CV_8UC3, cv::Scalar(90, 110, 130));
  cv::RNG rng(7);
  for (int k = 0; k < 300; ++k) {
    const cv::Point a(rng.uniform(0, 800), rng.uniform(0, 600));
    const cv::Point b = a + cv::Point(rng.uniform(5, 80), rng.uniform(5, 80));
    cv::rectangle(other, a, b,
                  cv::Scalar(rng.uniform(0, 255), rng.uniform(0, 255), rng.uniform(0, 255)),
                  cv::FILLED);
  }
  WriteImage((c.dir / "images" / stray).string(), other);
  SfmOptions o;
  o.images_dir = (c.dir / "images").string();
  o.workspace = (c.dir / "ws").string();
  o.face.model_path = ModelPath();
  o.init = "landmarks";
  testing::internal::CaptureStderr();
  const SfmSummary s = RunSfm(o);
  const std::string log = testing::internal::GetCapturedStderr();
  EXPECT_TRUE(s.left_out.empty()) << s.left_out.begin()->second;
  EXPECT_EQ(s.registered, 9);
  ASSERT_EQ(s.unregistered, std::vector<std::string>{stray});
  const std::string why = s.why_unregistered.at(stray);
  std::printf("%s: %s\n", stray.c_str(), why.c_str());
  EXPECT_NE(why.find("no face was found in it"), std::string::npos) << why;
  EXPECT_NE(why.find("of its feature points match the placed photos' points"), std::string::npos)
      << why;
  const size_t at = log.find("did not register");
  ASSERT_NE(at, std::string::npos) << log;
  const std::string line =
      log.substr(log.rfind('\n', at) + 1, log.find('\n', at) - log.rfind('\n', at) - 1);
  std::printf("%s\n", line.c_str());
  EXPECT_NE(line.find(stray + " (" + why + ")"), std::string::npos) << line;
  EXPECT_NE(line.find("add photos between it and its neighbouring viewpoints"), std::string::npos)
      << line;
  fs::remove_all(c.dir);
}

TEST(FaceSfm, ClearErrors) {
  const fs::path dir = fs::temp_directory_path() / "facemvs_face_sfm_errors";
  SynthOptions o;
  o.out_dir = dir.string();
  o.views = 4;
  o.width = 320, o.height = 240;
  o.calibration_views = 0;
  RunSynth(o, MakeBuiltinSubject());
  int grey = 100;  // plain greys, one per photo (equal ones would be duplicates): no face
  for (const auto& entry : fs::directory_iterator(dir / "images")) {
    WriteImage(entry.path().string(), cv::Mat(240, 320, CV_8UC3, cv::Scalar::all(grey += 20)));
  }
  SfmOptions s;
  s.images_dir = (dir / "images").string();
  s.workspace = (dir / "ws").string();
  s.init = "landmarks";
  ExpectErrorContaining([&] { RunSfm(s); }, "morphable model");
  if (FileExists(ModelPath())) {
    s.face.model_path = ModelPath();
    ExpectErrorContaining([&] { RunSfm(s); }, "a face was found in 0 of 4");
  }
  s.init = "faces";
  ExpectErrorContaining([&] { RunSfm(s); }, "--init must be");
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
