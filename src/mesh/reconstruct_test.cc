#include "facemvs/mesh/reconstruct.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <random>

#include "expect_error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/eval/geometry_metrics.h"
#include "facemvs/mvs/depth_stage.h"
#include "facemvs/mvs/fusion.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

// A hemisphere of radius 0.1 m sampled at about 1 mm with outward normals, 0.1 mm noise, and
// a 4 mm hole at the pole.
TriangleMesh Hemisphere() {
  TriangleMesh cloud;
  std::mt19937 rng(1);
  std::normal_distribution<float> g;
  const int n = 60000;
  for (int i = 0; i < n; ++i) {
    Eigen::Vector3f d(g(rng), g(rng), g(rng));
    d.normalize();
    if (d.z() < 0) d.z() = -d.z();
    if (Eigen::Vector2f(d.x(), d.y()).norm() * 0.1f < 0.002f) continue;
    cloud.vertices.push_back(0.1f * d + 0.0001f * Eigen::Vector3f(g(rng), g(rng), g(rng)));
    cloud.normals.push_back(d);
    cloud.colors.emplace_back(0.8f, 0.6f, 0.5f);
  }
  return cloud;
}

// 95th percentile of |r - R| over the vertices.
double RadiusError(const TriangleMesh& mesh) {
  std::vector<double> e;
  for (const auto& v : mesh.vertices) e.push_back(std::abs(v.norm() - 0.1));
  std::sort(e.begin(), e.end());
  return e[e.size() * 95 / 100];
}

TEST(Reconstruct, HemispherePoissonAndAdvancingFront) {
  const TriangleMesh cloud = Hemisphere();
  for (const char* method : {"poisson", "advancing_front"}) {
    MeshOptions o;
    o.method = method;
    o.grid = 0;
    MeshSummary s;
    const TriangleMesh mesh = ReconstructSurface(cloud, o, &s);
    std::printf("%s: %ld points, spacing %.2f mm, %ld faces (%ld trimmed), %ld holes filled, "
                "%d boundary loops, manifold %d, |r - R| p95 %.3f mm, %.2f s\n",
                method, long(s.used_points), 1000 * s.spacing, long(s.faces),
                long(s.faces_trimmed), long(s.holes_filled), s.boundary_loops, s.manifold,
                1000 * RadiusError(mesh), s.seconds);
    EXPECT_TRUE(s.manifold);
    EXPECT_LE(RadiusError(mesh), 0.0005);
    // No invented bottom: nothing below the equator beyond the trimming tolerance.
    float lowest = 1;
    for (const auto& v : mesh.vertices) lowest = std::min(lowest, v.z());
    EXPECT_GE(lowest, -0.005f);
    // The pole hole (4 mm across, a few dozen boundary edges) is closed.
    for (const auto& loop : BoundaryLoops(mesh)) {
      Eigen::Vector3f c = Eigen::Vector3f::Zero();
      for (int v : loop) c += mesh.vertices[v] / loop.size();
      EXPECT_LT(c.z(), 0.09f) << "a hole near the pole remains";
    }
    EXPECT_TRUE(mesh.HasColors() && mesh.HasNormals());
    // Outward orientation.
    double outward = 0;
    for (size_t i = 0; i < mesh.vertices.size(); ++i) outward += mesh.normals[i].dot(mesh.vertices[i]);
    EXPECT_GT(outward, 0);
  }
}

TEST(Reconstruct, DecimationReachesTheTarget) {
  MeshOptions o;
  o.target_faces = 5000;
  MeshSummary s;
  ReconstructSurface(Hemisphere(), o, &s);
  EXPECT_LE(s.faces, 5000);
  EXPECT_GE(s.faces, 4500);
  EXPECT_TRUE(s.manifold);
}

// Fused clouds are sparser where the photos match poorly (smooth skin, where the face model's
// fill points lie wider apart too) and carry a few stray points: the strays go, the sparse
// surface stays.
TEST(Reconstruct, SparsePatchKeptStrayPointsRemoved) {
  TriangleMesh cloud;
  std::mt19937 rng(2);
  std::normal_distribution<float> g;
  std::uniform_real_distribution<float> u(0, 1);
  const auto in_patch = [](const Eigen::Vector3f& d) { return d.x() > 0.5f && d.z() > 0.3f; };
  for (int i = 0; i < 60000; ++i) {
    Eigen::Vector3f d(g(rng), g(rng), g(rng));
    d.normalize();
    if (d.z() < 0) d.z() = -d.z();
    if (in_patch(d) && u(rng) > 0.4f) continue;  // about 1.6x the spacing there
    cloud.vertices.push_back(0.1f * d + 0.0001f * Eigen::Vector3f(g(rng), g(rng), g(rng)));
    cloud.normals.push_back(d);
  }
  for (int i = 0; i < 100; ++i) {
    Eigen::Vector3f d(g(rng), g(rng), std::abs(g(rng)));
    d.normalize();
    cloud.vertices.push_back((0.1f + 0.015f + 0.015f * u(rng)) * d);
    cloud.normals.push_back(d);
  }
  // Directions in the patch, away from its edges.
  std::vector<Eigen::Vector3f> probes;
  while (probes.size() < 500) {
    Eigen::Vector3f d(g(rng), g(rng), std::abs(g(rng)));
    d.normalize();
    if (d.x() > 0.6f && d.z() > 0.4f) probes.push_back(0.1f * d);
  }
  const auto patch_covered = [&](const TriangleMesh& mesh) {
    int covered = 0;
    for (const auto& p : probes) {
      float best = 1;
      for (const auto& v : mesh.vertices) best = std::min(best, (v - p).squaredNorm());
      covered += best < 0.002f * 0.002f;
    }
    return covered / static_cast<double>(probes.size());
  };
  MeshOptions o;
  o.grid = 0;
  MeshSummary s;
  const TriangleMesh mesh = ReconstructSurface(cloud, o, &s);
  MeshOptions fraction = o;  // the farthest 2 % whatever their distance
  fraction.outlier_spacings = 0;
  const double by_fraction = patch_covered(ReconstructSurface(cloud, fraction));
  double farthest = 0;
  for (const auto& v : mesh.vertices) farthest = std::max(farthest, std::abs(v.norm() - 0.1));
  const double covered = patch_covered(mesh);
  std::printf("%ld outliers removed; patch covered %.3f (by a fixed fraction: %.3f); farthest "
              "vertex %.2f mm off the sphere\n",
              long(s.outliers_removed), covered, by_fraction, 1000 * farthest);
  EXPECT_GE(covered, 0.995);
  EXPECT_LT(by_fraction, covered);  // the patch is sparse enough to tell the two apart
  EXPECT_LE(farthest, 0.002);
  EXPECT_GE(s.outliers_removed, 90);  // the 100 strays, not the patch
  EXPECT_LE(s.outliers_removed, 200);
}

TEST(Reconstruct, BadInput) {
  TriangleMesh few;
  few.vertices.resize(10);
  ExpectErrorContaining([&] { ReconstructSurface(few, MeshOptions()); }, "at least 100");
  TriangleMesh no_normals = Hemisphere();
  no_normals.normals.clear();
  MeshOptions poisson;
  poisson.method = "poisson";
  ExpectErrorContaining([&] { ReconstructSurface(no_normals, poisson); }, "normals");
  MeshOptions bad;
  bad.method = "marching";
  ExpectErrorContaining([&] { ReconstructSurface(Hemisphere(), bad); }, "--method");
  MeshStageOptions stage;
  stage.workspace = (fs::temp_directory_path() / "mesh_empty").string();
  fs::create_directories(stage.workspace);
  ExpectErrorContaining([&] { RunMeshStage(stage); }, "fused.ply");
}

// The shared scan, 24 views 800x600 with true cameras and every fourth view held out of depth
// and fusion: the mesh against the scan in the face region.
TEST(Reconstruct, SharedScanHeldOutViews) {
  const std::string scan = std::string(FACEMVS_SHARED_DIR) + "/scans/lee_perry_smith/head.obj";
  if (!FileExists(scan)) GTEST_SKIP() << "shared scan not found at " << scan;
  const fs::path dir = fs::temp_directory_path() / "mesh_scan";
  SynthOptions so;
  so.out_dir = dir.string();
  so.calibration_views = 0;
  RunSynth(so, LoadMeshSubject(scan));
  const SparseModel all = ReadSparseModelText((dir / "sparse").string());
  SparseModel kept = all;
  int index = 0;
  for (const auto& [id, image] : all.images) {
    if (index++ % 4 == 3) kept.images.erase(id);
  }
  WriteSparseModelText(kept, (dir / "sparse").string());
  DepthStageOptions d;
  d.workspace = dir.string();
  RunDepthStage(d);
  FusionOptions f;
  f.workspace = dir.string();
  RunFusion(f);
  MeshStageOptions m;
  m.workspace = dir.string();
  const MeshSummary s = RunMeshStage(m);
  const TriangleMesh mesh = ReadPlyFile((dir / "mesh/mesh.ply").string());
  const GeometryMetrics g = EvaluateGeometry(ReadObjFile((dir / "truth/mesh.obj").string()), mesh,
                                             &all, GeometryEvalOptions());
  // Holes in the face region: boundary loops inside the 55-degree face cone.
  Eigen::Vector3d center, forward;
  ASSERT_TRUE(EstimateCaptureFrame(all, &center, &forward));
  double largest_hole_mm = 0;
  std::vector<std::vector<int>> loops = BoundaryLoops(mesh);
  // The longest loop is the mesh's outer border (around neck and scalp), not a hole.
  std::sort(loops.begin(), loops.end(), [](const auto& a, const auto& b) { return a.size() > b.size(); });
  if (!loops.empty()) loops.erase(loops.begin());
  for (const auto& loop : loops) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (int v : loop) c += mesh.vertices[v].cast<double>() / loop.size();
    if ((c - center).normalized().dot(forward) < std::cos(55 * M_PI / 180)) continue;
    double across = 0;
    for (int a : loop) {
      for (int b : loop) across = std::max(across, double((mesh.vertices[a] - mesh.vertices[b]).norm()));
    }
    largest_hole_mm = std::max(largest_hole_mm, 1000 * across);
    if (across > 0.002) {
      std::printf("hole: %zu edges, %.1f mm across, centre %.3f %.3f %.3f\n", loop.size(),
                  1000 * across, c.x(), c.y(), c.z());
    }
  }
  std::printf("scan mesh (18 of 24 views): %ld faces in %.1f s; accuracy median %.3f mm mean "
              "%.3f mm, recall %.3f, F %.3f at 1 mm; largest face-region hole %.2f mm across; "
              "manifold %d\n",
              long(s.faces), s.seconds, g.accuracy_median_mm, g.accuracy_mean_mm, g.recall,
              g.fscore, largest_hole_mm, s.manifold);
  EXPECT_LE(g.accuracy_median_mm, 0.3);
  EXPECT_GE(g.recall, 0.95);
  EXPECT_LE(largest_hole_mm, 2.0);
  EXPECT_TRUE(s.manifold);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
