#include "facemvs/eval/geometry_metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/synth/procedural_head.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

struct Subject {
  TriangleMesh mesh;
  SparseModel cameras;
  Eigen::Vector3d center;
};

Subject Load(bool scan) {
  Subject s;
  if (scan) {
    s.mesh = ReadObjFile(std::string(FACEMVS_SHARED_DIR) + "/scans/lee_perry_smith/head.obj");
    s.center = EstimateHeadCenter(s.mesh);
  } else {
    s.mesh = MakeProceduralHead();
    s.center = Eigen::Vector3d::Zero();
  }
  SynthOptions o;
  o.out_dir = "unused";
  s.cameras = MakeArcCameras(o, s.center);  // the default 24 views over 180 degrees
  return s;
}

TriangleMesh Displaced(const TriangleMesh& mesh, float offset) {
  TriangleMesh out = mesh;
  out.ComputeVertexNormals();
  for (size_t v = 0; v < out.vertices.size(); ++v) out.vertices[v] += offset * out.normals[v];
  return out;
}

// The subject's left half of the face (+x, front) removed.
TriangleMesh LeftHalfRemoved(const TriangleMesh& mesh, const Eigen::Vector3d& center) {
  TriangleMesh out = mesh;
  out.faces.clear();
  out.face_texcoords.clear();
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    const auto& t = mesh.faces[f];
    const Eigen::Vector3f c = (mesh.vertices[t[0]] + mesh.vertices[t[1]] + mesh.vertices[t[2]]) / 3;
    if (c.x() > center.x() && c.z() > center.z()) continue;
    out.faces.push_back(t);
    if (mesh.HasTexture()) out.face_texcoords.push_back(mesh.face_texcoords[f]);
  }
  return out;
}

class GeometryMetricsTest : public ::testing::TestWithParam<bool> {
 protected:
  void SetUp() override {
    if (GetParam() &&
        !FileExists(std::string(FACEMVS_SHARED_DIR) + "/scans/lee_perry_smith/head.obj")) {
      GTEST_SKIP() << "shared scan not found under " << FACEMVS_SHARED_DIR;
    }
    subject_ = Load(GetParam());
  }
  Subject subject_;
};

TEST_P(GeometryMetricsTest, SelfIsZeroDisplacedIsHalfMillimetreHalfRemovedHalvesRecall) {
  const GeometryEvalOptions options;
  const GeometryMetrics self = EvaluateGeometry(subject_.mesh, subject_.mesh, &subject_.cameras,
                                                options);
  std::printf("self: accuracy median %.4f mm, completeness median %.4f mm, F %.4f, %ld samples\n",
              self.accuracy_median_mm, self.completeness_median_mm, self.fscore,
              static_cast<long>(self.reference_samples));
  EXPECT_LT(self.accuracy_mean_mm, 1e-3);
  EXPECT_LT(self.completeness_mean_mm, 1e-3);
  EXPECT_DOUBLE_EQ(self.fscore, 1.0);
  EXPECT_GT(self.reference_samples, 100000);

  const GeometryMetrics shifted =
      EvaluateGeometry(subject_.mesh, Displaced(subject_.mesh, 0.0005f), &subject_.cameras, options);
  std::printf("displaced 0.5 mm: accuracy median %.4f mm, mean %.4f mm, completeness median %.4f mm\n",
              shifted.accuracy_median_mm, shifted.accuracy_mean_mm, shifted.completeness_median_mm);
  EXPECT_NEAR(shifted.accuracy_median_mm, 0.50, 0.02);
  EXPECT_NEAR(shifted.completeness_median_mm, 0.50, 0.02);
  EXPECT_DOUBLE_EQ(shifted.recall, 1.0);

  GeometryEvalOptions keep = options;
  keep.keep_missed = true;
  const GeometryMetrics half = EvaluateGeometry(
      subject_.mesh, LeftHalfRemoved(subject_.mesh, subject_.center), &subject_.cameras, keep);
  std::printf("left half removed: recall %.4f, precision %.4f, F %.4f, %zu missed samples\n",
              half.recall, half.precision, half.fscore, half.missed.size());
  EXPECT_NEAR(half.recall, 0.5, 0.08);
  EXPECT_GT(half.precision, 0.99);  // what remains is exact
  // The missed samples lie on the removed half (x above the centre's), none well off it.
  EXPECT_NEAR(static_cast<double>(half.missed.size()) / half.reference_samples, 1 - half.recall,
              1e-9);
  int64_t off = 0;
  for (const auto& p : half.missed) off += p.x() < subject_.center.x() - 0.002;
  EXPECT_EQ(off, 0);
  EXPECT_TRUE(self.missed.empty());  // only kept when asked
}

INSTANTIATE_TEST_SUITE_P(BuiltinAndScan, GeometryMetricsTest, ::testing::Values(false, true),
                         [](const auto& info) { return info.param ? "scan" : "builtin"; });

TEST(GeometryMetrics, PointCloudTargetAndCameraAlignment) {
  Subject s = Load(false);
  // A point cloud of the surface, mapped by a similarity along with the cameras.
  TriangleMesh cloud;
  const SurfaceSamples samples = SampleSurface(s.mesh, 0.0005, 3);
  for (const auto& p : samples.points) cloud.vertices.push_back(p.cast<float>());
  Sim3d sim;
  sim.scale = 3.0;
  sim.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.4, Eigen::Vector3d(1, 1, 0).normalized()));
  sim.translation = Eigen::Vector3d(0.5, -1, 2);
  TransformMesh(sim, &cloud);
  SparseModel moved = s.cameras;
  for (auto& [id, image] : moved.images) {
    const Rigid3d world_from_cam = image.cam_from_world.Inverse();
    Rigid3d new_world_from_cam(sim.rotation * world_from_cam.rotation,
                               sim * world_from_cam.translation);
    image.cam_from_world = new_world_from_cam.Inverse();
  }
  const Sim3d back = AlignCameraCenters(moved, s.cameras);
  EXPECT_NEAR(back.scale, 1.0 / 3.0, 1e-9);
  TransformMesh(back, &cloud);
  GeometryEvalOptions options;
  const GeometryMetrics m = EvaluateGeometry(s.mesh, cloud, &s.cameras, options);
  EXPECT_LT(m.accuracy_median_mm, 1e-3);
  // Points 0.5 mm apart: the completeness distances are those of a 0.5 mm sampling.
  EXPECT_LT(m.completeness_median_mm, 0.4);
  EXPECT_GT(m.recall, 0.99);
}

// A cloud left 1 mm and 0.2 degrees off by its cameras, with a third of it noise-free and the
// rest 0.1 mm noisy: ICP takes out the offset, not the noise.
TEST(GeometryMetrics, IcpRefinesACameraAlignment) {
  Subject s = Load(false);
  TriangleMesh cloud;
  const SurfaceSamples samples = SampleSurface(s.mesh, 0.0005, 5);
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0, 0.0001);
  for (size_t i = 0; i < samples.points.size(); ++i) {
    const double e = i % 3 == 0 ? 0 : noise(rng);
    cloud.vertices.push_back((samples.points[i] + e * samples.normals[i]).cast<float>());
  }
  GeometryEvalOptions options;
  const GeometryMetrics exact = EvaluateGeometry(s.mesh, cloud, &s.cameras, options);
  Sim3d off;
  off.scale = 1.002;
  off.rotation = Eigen::Quaterniond(
      Eigen::AngleAxisd(0.2 * M_PI / 180, Eigen::Vector3d(0, 1, 0.3).normalized()));
  off.translation = Eigen::Vector3d(0.0008, -0.0005, 0.0003);
  TransformMesh(off, &cloud);
  const GeometryMetrics before = EvaluateGeometry(s.mesh, cloud, &s.cameras, options);
  const Sim3d icp = RefineAlignmentToReference(s.mesh, cloud, &s.cameras, options);
  TransformMesh(icp, &cloud);
  const GeometryMetrics after = EvaluateGeometry(s.mesh, cloud, &s.cameras, options);
  std::printf("accuracy median: in place %.4f mm, moved %.4f mm, after ICP %.4f mm (scale %.5f)\n",
              exact.accuracy_median_mm, before.accuracy_median_mm, after.accuracy_median_mm,
              icp.scale);
  EXPECT_GT(before.accuracy_median_mm, 0.4);
  EXPECT_NEAR(after.accuracy_median_mm, exact.accuracy_median_mm, 0.005);
  EXPECT_NEAR(icp.scale * off.scale, 1.0, 2e-4);
  // Nothing near the reference: refused in one sentence.
  Sim3d far;
  far.translation = Eigen::Vector3d(0.5, 0, 0);
  TransformMesh(far, &cloud);
  EXPECT_THROW(RefineAlignmentToReference(s.mesh, cloud, &s.cameras, options), Error);
}

TEST(GeometryMetrics, FaceRegionNeedsCameras) {
  const TriangleMesh head = MakeProceduralHead({32, 64, 64, 1});
  EXPECT_THROW(EvaluateGeometry(head, head, nullptr, GeometryEvalOptions()), Error);
  GeometryEvalOptions all;
  all.region = EvalRegion::kAll;
  all.sample_spacing_m = 0.002;
  EXPECT_NEAR(EvaluateGeometry(head, head, nullptr, all).fscore, 1.0, 1e-12);
  EXPECT_THROW(EvaluateGeometry(head, TriangleMesh(), nullptr, all), Error);
}

}  // namespace
}  // namespace facemvs
