#include "facemvs/synth/synth.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/exif.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/synth/procedural_head.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

std::string TempDir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("facemvs_synth_test_" + name);
  fs::remove_all(p);
  return p.string();
}

SynthOptions SmallOptions(const std::string& out) {
  SynthOptions o;
  o.out_dir = out;
  o.views = 5;
  o.width = 320;
  o.height = 240;
  o.calibration_views = 3;
  return o;
}

// Realistic photos before a plain background, no chessboard.
SynthOptions RealisticSmallOptions(const std::string& out, int views) {
  SynthOptions o = SmallOptions(out);
  o.views = views;
  o.calibration_views = 0;
  o.MakeRealistic();
  o.background = SynthBackground::kPlain;
  return o;
}

TEST(Synth, BuiltinCaptureIsCompleteAndDeterministic) {
  const SynthSubject subject = MakeBuiltinSubject();
  const std::string a = TempDir("a"), b = TempDir("b"), c = TempDir("c");
  SynthOptions o = SmallOptions(a);
  o.noise_sigma = 0.01;
  o.exposure_jitter = 0.1;
  RunSynth(o, subject);
  o.out_dir = b;
  RunSynth(o, subject);
  o.out_dir = c;
  o.seed = 1;
  RunSynth(o, subject);
  for (int i = 0; i < 5; ++i) {
    const std::string name = "images/view_00" + std::to_string(i) + ".png";
    EXPECT_EQ(ReadFileToString(JoinPath(a, name)), ReadFileToString(JoinPath(b, name)));
    EXPECT_NE(ReadFileToString(JoinPath(a, name)), ReadFileToString(JoinPath(c, name)));
  }
  const SparseModel model = ReadSparseModelText(JoinPath(a, "sparse"));
  EXPECT_EQ(model.images.size(), 5u);
  // Cameras on the arc look at the head centre from 0.6 m.
  for (const auto& [id, image] : model.images) {
    EXPECT_NEAR(image.ProjectionCenter().norm(), 0.6, 1e-9);
    const Eigen::Vector3d center_in_cam = image.cam_from_world * Eigen::Vector3d::Zero();
    EXPECT_NEAR(center_in_cam.head<2>().norm(), 0, 1e-9);
  }
  const nlohmann::json truth = nlohmann::json::parse(ReadFileToString(JoinPath(a, "truth/truth.json")));
  EXPECT_EQ(truth["units"], "metres");
  EXPECT_EQ(truth["options"]["seed"], 0);
  EXPECT_TRUE(FileExists(JoinPath(a, "truth/mesh.obj")));
  EXPECT_TRUE(FileExists(JoinPath(a, "calibration/board_02.png")));
  // No staging folder is left behind.
  for (const auto& entry : fs::directory_iterator(fs::path(a).parent_path())) {
    EXPECT_EQ(entry.path().string().find("facemvs_synth_test_a.partial"), std::string::npos);
  }
}

// Realistic photos are JPEGs that record their lens as a phone does (whole millimetres, 35 mm
// equivalent): within 1 % of the true focal length.
TEST(Synth, RealisticPhotosRecordTheirLensInExif) {
  const std::string dir = TempDir("exif");
  SynthOptions o = RealisticSmallOptions(dir, 2);
  RunSynth(o, MakeBuiltinSubject());
  const SparseModel model = ReadSparseModelText(JoinPath(dir, "sparse"));
  const double fx = model.cameras.begin()->second.params[0];
  for (const auto& [id, image] : model.images) {
    const ExifFocal f = ReadExifFocal(JoinPath(dir, "images/" + image.name));
    ASSERT_TRUE(f.Known()) << image.name;
    EXPECT_EQ(f.focal_35mm, std::round(f.focal_35mm));
    EXPECT_NEAR(f.FocalPixels(o.width, o.height) / fx, 1, 0.01) << image.name;
    EXPECT_EQ(ReadImage(JoinPath(dir, "images/" + image.name)).cols, o.width);
  }
  o.realism.exif_focal = false;
  o.out_dir = TempDir("no_exif");
  RunSynth(o, MakeBuiltinSubject());
  EXPECT_FALSE(ReadExifFocal(JoinPath(o.out_dir, "images/view_000.jpg")).Known());
}

// At the true vertices' projections (bilinear, pixel centres at +0.5, where all four pixels
// have depth) through `image`'s camera: how far the capture's depth map is from the vertex
// depth, sorted; vertices more than 5 mm off are taken as hidden from the view.
std::vector<double> DepthErrorsAtVertices(const std::string& out, const SparseModel& model,
                                          const Image& image) {
  const TriangleMesh mesh = ReadObjFile(JoinPath(out, "truth/mesh.obj"));
  const Camera& camera = model.CameraOf(image);
  const cv::Mat depth =
      ReadDenseMapFile(JoinPath(out, "truth/depth_maps/" + image.name + ".geometric.bin"));
  std::vector<double> errors;
  for (size_t v = 0; v < mesh.vertices.size(); v += 37) {
    const Eigen::Vector3d pc = image.cam_from_world * mesh.vertices[v].cast<double>();
    if (pc.z() <= 0) continue;
    const Eigen::Vector2d px = camera.Project(pc);
    const double fx = px.x() - 0.5, fy = px.y() - 0.5;
    const int x = static_cast<int>(std::floor(fx)), y = static_cast<int>(std::floor(fy));
    if (x < 0 || y < 0 || x >= depth.cols - 1 || y >= depth.rows - 1) continue;
    const float d00 = depth.at<float>(y, x), d01 = depth.at<float>(y, x + 1);
    const float d10 = depth.at<float>(y + 1, x), d11 = depth.at<float>(y + 1, x + 1);
    if (std::min({d00, d01, d10, d11}) <= 0) continue;
    const double ax = fx - x, ay = fy - y;
    const double d = (1 - ay) * ((1 - ax) * d00 + ax * d01) + ay * ((1 - ax) * d10 + ax * d11);
    if (std::abs(d - pc.z()) > 0.005) continue;  // hidden from this view, or at an edge
    errors.push_back(std::abs(d - pc.z()));
  }
  std::sort(errors.begin(), errors.end());
  return errors;
}

TEST(Synth, TrueDepthMatchesTheTruthMeshAlongRays) {
  const std::string out = TempDir("depth");
  SynthOptions o = SmallOptions(out);
  o.k1 = -0.1;
  o.calibration_views = 0;
  RunSynth(o, MakeBuiltinSubject());
  const SparseModel model = ReadSparseModelText(JoinPath(out, "sparse"));
  const Image& image = model.images.at(3);
  const cv::Mat mask = ReadGrayImage(JoinPath(out, "truth/masks/" + image.name));
  EXPECT_EQ(mask.size(), cv::Size(320, 240));
  EXPECT_GT(cv::countNonZero(mask), 5000);
  const std::vector<double> errors = DepthErrorsAtVertices(out, model, image);
  ASSERT_GT(errors.size(), 200u);
  const double worst = errors[errors.size() * 95 / 100];
  std::printf("depth check: %zu vertices, median %.2e m, 95%% %.2e m, max %.2e m\n",
              errors.size(), errors[errors.size() / 2], worst, errors.back());
  // A half-pixel convention error would give a median of about 0.5 mm here; bilinear
  // interpolation over the curved surface alone gives tens of micrometres.
  EXPECT_LT(errors[errors.size() / 2], 1e-4);
  EXPECT_LT(worst, 1e-3);  // 95 % within 1 mm (the rest at occluding edges)
}

// A photo pixel integrates its area: with 2 x 2 samples each pixel is the box mean of the
// photo rendered at twice the size with one sample per pixel (rounded once instead of per
// sample: within 1 level), and the outline's pixels lie between the head and the room.
TEST(Synth, PhotoPixelsAreAreaMeansOfTheirSamples) {
  const std::string fine_dir = TempDir("area_fine"), area_dir = TempDir("area");
  SynthOptions o = SmallOptions(fine_dir);
  o.views = 2;
  o.calibration_views = 0;
  o.background = SynthBackground::kClutter;
  o.width = 2 * 160, o.height = 2 * 120;
  o.supersample = 1;
  RunSynth(o, MakeBuiltinSubject());
  o.out_dir = area_dir;
  o.width = 160, o.height = 120;
  o.supersample = 2;
  RunSynth(o, MakeBuiltinSubject());
  const SparseModel model = ReadSparseModelText(JoinPath(area_dir, "sparse"));
  for (const auto& [id, image] : model.images) {
    const cv::Mat fine = ReadImage(JoinPath(fine_dir, "images/" + image.name));
    const cv::Mat area = ReadImage(JoinPath(area_dir, "images/" + image.name));
    cv::Mat fine_mean, diff;
    cv::resize(fine, fine_mean, area.size(), 0, 0, cv::INTER_AREA);
    cv::absdiff(fine_mean, area, diff);
    double worst = 0;
    cv::minMaxLoc(diff.reshape(1), nullptr, &worst);
    EXPECT_LE(worst, 1.0) << image.name;
    // The truth stays at the pixel centres, at the photo's size.
    const cv::Mat mask = ReadGrayImage(JoinPath(area_dir, "truth/masks/" + image.name));
    EXPECT_EQ(mask.size(), area.size()) << image.name;
  }
  fs::remove_all(fine_dir);
  fs::remove_all(area_dir);
}

// The subject moves between realistic shots: truth/sparse_subject holds each shot's camera
// relative to the subject as it stood, which is the frame the truth depth maps and mesh share;
// the room's cameras (sparse) are off by the recorded motion.
TEST(Synth, MovingSubjectsCamerasAreTheDepthMapsFrame) {
  const std::string out = TempDir("moving");
  SynthOptions o = RealisticSmallOptions(out, 3);
  o.realism.expression_jitter = 0;  // the truth mesh is then each shot's surface
  RunSynth(o, MakeBuiltinSubject());
  const SparseModel room = ReadSparseModelText(JoinPath(out, "sparse"));
  const SparseModel subject = ReadSparseModelText(JoinPath(out, "truth/sparse_subject"));
  const nlohmann::json truth =
      nlohmann::json::parse(ReadFileToString(JoinPath(out, "truth/truth.json")));
  ASSERT_EQ(subject.images.size(), room.images.size());
  ASSERT_EQ(truth["shots"].size(), room.images.size());
  size_t shot = 0;
  for (const auto& [id, image] : room.images) {
    const Image& moved = subject.images.at(id);
    EXPECT_EQ(moved.name, image.name);
    const double deg =
        moved.cam_from_world.rotation.angularDistance(image.cam_from_world.rotation) * 180 / M_PI;
    const double recorded = truth["shots"][shot++]["subject_motion_deg"];
    EXPECT_GT(recorded, 0.05) << image.name;
    EXPECT_NEAR(deg, recorded, 1e-6) << image.name;
    const std::vector<double> through_subject = DepthErrorsAtVertices(out, subject, moved);
    const std::vector<double> through_room = DepthErrorsAtVertices(out, room, image);
    ASSERT_GT(through_subject.size(), 200u) << image.name;
    ASSERT_GT(through_room.size(), 50u) << image.name;
    const double subject_median = through_subject[through_subject.size() / 2];
    const double room_median = through_room[through_room.size() / 2];
    std::printf("%s: moved %.3f deg; depth off the mesh by %.2e m through the subject's "
                "camera, %.2e m through the room's\n",
                image.name.c_str(), recorded, subject_median, room_median);
    EXPECT_LT(subject_median, 1e-4) << image.name;
    EXPECT_GT(room_median, 3 * subject_median) << image.name;
  }
}

TEST(Synth, ChessboardPhotosAreDetectedWhereBoardJsonSays) {
  const std::string out = TempDir("boards");
  SynthOptions o = SmallOptions(out);
  o.width = 800;
  o.height = 600;
  o.views = 3;
  o.k1 = -0.1;
  o.calibration_views = 4;
  RunSynth(o, MakeBuiltinSubject());
  const nlohmann::json board =
      nlohmann::json::parse(ReadFileToString(JoinPath(out, "calibration/board.json")));
  const Camera camera = ReadSparseModelText(JoinPath(out, "sparse")).cameras.at(1);
  ASSERT_EQ(board["images"].size(), 4u);
  for (const auto& shot : board["images"]) {
    const cv::Mat gray = ReadGrayImage(JoinPath(out, "calibration/" + shot["name"].get<std::string>()));
    std::vector<cv::Point2f> corners;
    ASSERT_TRUE(cv::findChessboardCornersSB(gray, cv::Size(9, 6), corners))
        << shot["name"];
    const auto& p = shot["cam_from_board"];
    Rigid3d cam_from_board(Eigen::Quaterniond(p["qw"], p["qx"], p["qy"], p["qz"]),
                           Eigen::Vector3d(p["tx"], p["ty"], p["tz"]));
    // Inner corner (i, j) is at ((i + 1) s, (j + 1) s) on the board; OpenCV's order may start
    // at either end, so compare with the nearest true corner.
    double worst = 0;
    for (const auto& c : corners) {
      double best = 1e9;
      for (int j = 0; j < 6; ++j) {
        for (int i = 0; i < 9; ++i) {
          const Eigen::Vector3d pb((i + 1) * 0.024, (j + 1) * 0.024, 0);
          // OpenCV: pixel centres at integers; ours at +0.5.
          const Eigen::Vector2d px =
              camera.Project(cam_from_board * pb) - Eigen::Vector2d(0.5, 0.5);
          best = std::min(best, (px - Eigen::Vector2d(c.x, c.y)).norm());
        }
      }
      worst = std::max(worst, best);
    }
    EXPECT_LT(worst, 0.3) << shot["name"];
  }
}

TEST(Synth, ModelSubjectHasLandmarksAndFaceMasks) {
  const std::string model = std::string(FACEMVS_MODEL_FILE);
  ASSERT_TRUE(FileExists(model)) << "the shipped model is missing: " << model;
  ModelSubjectOptions mo;
  mo.model_path = model;
  mo.identity_seed = 5;
  mo.expressions = {{"jawOpen", 0.3f}};
  const SynthSubject subject = MakeModelSubject(mo);
  EXPECT_TRUE(subject.mesh.HasColors());
  ASSERT_EQ(subject.truth["landmarks3d"].size(), 68u);
  EXPECT_EQ(subject.truth["identity_coefficients"].size(), 100u);
  const std::string out = TempDir("model");
  SynthOptions o = SmallOptions(out);
  o.width = 640;
  o.height = 480;
  o.views = 3;
  o.calibration_views = 0;
  o.elevation_jitter_deg = 0;
  RunSynth(o, subject);
  const SparseModel sparse = ReadSparseModelText(JoinPath(out, "sparse"));
  const Image& frontal = sparse.images.at(2);
  const cv::Mat face = ReadGrayImage(JoinPath(out, "truth/face_masks/" + frontal.name));
  const cv::Mat coverage = ReadGrayImage(JoinPath(out, "truth/masks/" + frontal.name));
  EXPECT_GT(cv::countNonZero(face), 10000);
  EXPECT_LT(cv::countNonZero(face), cv::countNonZero(coverage));
  // Nose and outer-lip landmarks project into the rendered face region (eye landmarks may
  // fall on the model's open eye holes).
  int inside = 0, total = 0;
  for (int i = 27; i < 60; ++i) {
    if (i >= 36 && i < 48) continue;
    const auto& l = subject.truth["landmarks3d"][i];
    const Eigen::Vector2d px = sparse.CameraOf(frontal).Project(
        frontal.cam_from_world * Eigen::Vector3d(l[0], l[1], l[2]));
    inside += face.at<uint8_t>(static_cast<int>(px.y()), static_cast<int>(px.x())) > 0;
    ++total;
  }
  EXPECT_EQ(inside, total);
}

// Issue 2's check on the real scan: in the cameras synth uses (24 views, 800x600), Embree and
// OSMesa agree to PSNR >= 35 dB and mask IoU >= 0.995, with and without lens distortion.
TEST(Synth, ScanCaptureEmbreeAndOSMesaAgree) {
  const std::string path = std::string(FACEMVS_SHARED_DIR) + "/scans/lee_perry_smith/head.obj";
  if (!FileExists(path)) GTEST_SKIP() << "shared scan not found at " << path;
  const SynthSubject subject = LoadMeshSubject(path);
  auto embree = CreateRenderer(RendererType::kEmbree, subject.mesh);
  auto osmesa = CreateRenderer(RendererType::kOSMesa, subject.mesh);
  for (double k1 : {0.0, -0.1}) {
    SynthOptions o;
    o.out_dir = "unused";
    o.k1 = k1;
    const SparseModel model = MakeArcCameras(o, subject.head_center);
    double min_psnr = 1e9, min_iou = 1;
    for (const auto& [id, image] : model.images) {
      const Camera& camera = model.CameraOf(image);
      const RenderResult a = embree->Render(camera, image.cam_from_world);
      const RenderResult b = osmesa->Render(camera, image.cam_from_world);
      cv::Mat diff;
      cv::absdiff(a.color, b.color, diff);
      const cv::Scalar mse = cv::mean(diff.mul(diff));
      min_psnr = std::min(min_psnr, -10 * std::log10((mse[0] + mse[1] + mse[2]) / 3));
      const double inter = cv::countNonZero(a.mask & b.mask);
      const double uni = cv::countNonZero(a.mask | b.mask);
      min_iou = std::min(min_iou, inter / uni);
    }
    std::printf("k1 %.2f: over %zu views, min PSNR %.2f dB, min mask IoU %.5f\n", k1,
                model.images.size(), min_psnr, min_iou);
    EXPECT_GE(min_psnr, 35.0);
    EXPECT_GE(min_iou, 0.995);
  }
}

TEST(Synth, BadOptionsAndSubjects) {
  SynthOptions o = SmallOptions(TempDir("bad"));
  o.views = 0;
  EXPECT_THROW(o.Check(), Error);
  o.views = 3;
  o.width = 0;
  EXPECT_THROW(o.Check(), Error);
  const std::string dir = TempDir("bad_mesh");
  CreateDirs(dir);
  TriangleMesh plain;
  plain.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  plain.faces = {{0, 1, 2}};
  WriteObjFile(plain, JoinPath(dir, "plain.obj"));
  EXPECT_THROW(LoadMeshSubject(JoinPath(dir, "plain.obj")), Error);
  EXPECT_THROW(LoadMeshSubject(JoinPath(dir, "missing.obj")), Error);
}

}  // namespace
}  // namespace facemvs
