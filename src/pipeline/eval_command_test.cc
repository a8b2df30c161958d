// The held-out measure must not flatter: a mesh that misses half the face scores lower than
// the whole one, its coverage says how much it misses.
#include "facemvs/pipeline/commands.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>

#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

struct Scores {
  double psnr = 0, coverage = 0;
};

Scores Measure(const fs::path& capture, const std::string& mesh, const fs::path& out) {
  RenderCommandOptions r;
  r.mesh_path = mesh;
  r.sparse_dir = (capture / "sparse").string();
  r.out_dir = out.string();
  RunRender(r);
  EvalCommandOptions e;
  e.photos_dir = (capture / "images").string();
  e.renders_dir = out.string();
  e.masks_dir = (capture / "truth/masks").string();
  e.out_json = (out / "report.json").string();
  const nlohmann::json report = RunEval(e);
  return {report["images"]["psnr_mean"].get<double>(),
          report["images"]["coverage_mean"].get<double>()};
}

TEST(Eval, HalfAMeshScoresLowerAndCoversHalf) {
  const fs::path dir = fs::temp_directory_path() / "eval_half_mesh";
  fs::remove_all(dir);
  SynthOptions s;
  s.out_dir = (dir / "capture").string();
  s.calibration_views = 0;
  s.views = 3;
  s.arc_deg = 20;  // near the front: from the side the cut shows the other half from inside
  s.width = 400;
  s.height = 300;
  const SynthSubject subject = MakeBuiltinSubject();
  RunSynth(s, subject);
  const std::string full_path = (dir / "capture/truth/mesh.obj").string();
  const TriangleMesh full = ReadObjFile(full_path);

  // The left half (x below the head's centre, the arc's axis) deleted.
  const double middle = subject.head_center.x();
  TriangleMesh half = full;
  half.faces.clear();
  half.face_texcoords.clear();
  for (size_t f = 0; f < full.faces.size(); ++f) {
    double x = 0;
    for (int k = 0; k < 3; ++k) x += full.vertices[full.faces[f][k]].x() / 3.0;
    if (x < middle) continue;
    half.faces.push_back(full.faces[f]);
    if (!full.face_texcoords.empty()) half.face_texcoords.push_back(full.face_texcoords[f]);
  }
  const std::string half_path = (dir / "half.obj").string();
  WriteObjFile(half, half_path);

  const Scores whole = Measure(dir / "capture", full_path, dir / "renders_full");
  const Scores part = Measure(dir / "capture", half_path, dir / "renders_half");
  std::printf("whole mesh: PSNR %.2f dB, coverage %.3f; left half deleted: PSNR %.2f dB, "
              "coverage %.3f\n",
              whole.psnr, whole.coverage, part.psnr, part.coverage);
  EXPECT_GE(whole.coverage, 0.98);
  EXPECT_GE(whole.psnr, 30.0);
  EXPECT_NEAR(part.coverage, 0.5, 0.15);
  EXPECT_LE(part.psnr, whole.psnr - 10);
  fs::remove_all(dir);
}

// A white plane whose edge crosses pixel column 20 at 40 % of its width: one sample at the
// centre calls the pixel wholly covered; the area-sampled render gives it half the plane's
// colour (the samples at 20.25 and 20.75), covered, with the plane's depth.
TEST(Render, EdgePixelsAreAveragedOverTheirArea) {
  const fs::path dir = fs::temp_directory_path() / "render_edge_pixels";
  fs::remove_all(dir);
  SparseModel model;
  Intrinsics k;
  k.fx = k.fy = 40, k.cx = 20, k.cy = 15;
  Camera camera = Camera::Create(CameraModel::kPinhole, 40, 30, k);
  camera.camera_id = 1;
  model.cameras[1] = camera;
  Image image;
  image.image_id = 1, image.camera_id = 1, image.name = "edge.png";
  model.images[1] = image;
  WriteSparseModelText(model, (dir / "sparse").string());
  // Pixel u = 20.4 at depth 1: x = (20.4 - cx) / fx.
  const float x0 = 0.4f / 40, z = 1;
  TriangleMesh plane;
  plane.vertices = {{x0, -2, z}, {3, -2, z}, {3, 2, z}, {x0, 2, z}};
  plane.faces = {{0, 1, 2}, {0, 2, 3}};
  plane.colors.assign(4, Eigen::Vector3f(1, 1, 1));
  const std::string mesh = (dir / "plane.ply").string();
  WritePlyFile(plane, mesh);
  for (const int s : {1, 2, 4}) {
    RenderCommandOptions r;
    r.mesh_path = mesh;
    r.sparse_dir = (dir / "sparse").string();
    r.out_dir = (dir / ("s" + std::to_string(s))).string();
    r.render.unlit = true;
    r.supersample = s;
    ASSERT_EQ(RunRender(r), 1);
    const cv::Mat color = ReadGrayImage(r.out_dir + "/edge.png");
    const cv::Mat mask = ReadGrayImage(r.out_dir + "/masks/edge.png");
    const cv::Mat depth = ReadDenseMapFile(r.out_dir + "/depth_maps/edge.png.geometric.bin");
    const int row = 15;
    std::printf("%d x %d samples: columns 19-21 %d %d %d, covered %d %d %d\n", s, s,
                color.at<uint8_t>(row, 19), color.at<uint8_t>(row, 20), color.at<uint8_t>(row, 21),
                mask.at<uint8_t>(row, 19), mask.at<uint8_t>(row, 20), mask.at<uint8_t>(row, 21));
    EXPECT_EQ(color.at<uint8_t>(row, 19), 0);
    EXPECT_NEAR(color.at<uint8_t>(row, 20), s == 1 ? 255 : 128, 1);
    EXPECT_EQ(color.at<uint8_t>(row, 21), 255);
    EXPECT_EQ(mask.at<uint8_t>(row, 19), 0);
    EXPECT_EQ(mask.at<uint8_t>(row, 20), 255);
    EXPECT_EQ(depth.at<float>(row, 19), 0);
    EXPECT_NEAR(depth.at<float>(row, 20), z, 1e-5);
  }
  RenderCommandOptions bad;
  bad.mesh_path = mesh, bad.sparse_dir = (dir / "sparse").string(), bad.out_dir = dir.string();
  bad.supersample = 5;
  EXPECT_THROW(RunRender(bad), Error);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
