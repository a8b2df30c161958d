#include "facemvs/morph/fit.h"

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Simple_cartesian.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <memory>
#include <random>

#include "expect_error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/morph/fit_stage.h"
#include "fit_costs.h"
#include "fit_scene.h"

namespace facemvs {
namespace {

using internal::kPoseSize;
using internal::MakeScene;
using internal::Scene;
using Kernel = CGAL::Simple_cartesian<double>;
using CgalPoint = Kernel::Point_3;
using CgalTriangle = Kernel::Triangle_3;
using AabbTree = CGAL::AABB_tree<CGAL::AABB_traits<
    Kernel, CGAL::AABB_triangle_primitive<Kernel, std::vector<CgalTriangle>::const_iterator>>>;
using RowMatrix = internal::RowMatrix;

// The projected fit on random rows: its Jacobians against central differences of the
// residual (total: through the optimal coefficients), and the Kaufman Jacobian's gradient
// against the gradient of the cost, which the envelope theorem makes equal.
TEST(ProjectedFit, JacobiansMatchFiniteDifferences) {
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  const int m = 60, p_size = 12;
  RowMatrix a(m, p_size), n(m, 3), points(m, 3);
  for (int i = 0; i < a.size(); ++i) a.data()[i] = g(rng);
  for (int i = 0; i < n.size(); ++i) n.data()[i] = g(rng);
  for (int i = 0; i < points.size(); ++i) points.data()[i] = g(rng);
  Eigen::VectorXd b(m), w(m);
  for (int i = 0; i < m; ++i) b[i] = g(rng), w[i] = 1 + std::abs(g(rng));
  const internal::ProjectedFit fit(a, b, n, points, w, 0.7, 1.3);
  double pose[kPoseSize] = {0.3, -0.2, 0.1, 0.05, -0.02, 0.6, std::log(0.8)};
  Eigen::VectorXd r;
  RowMatrix kaufman, total;
  fit.Residual(pose, &r, &kaufman, false);
  fit.Residual(pose, &r, &total, true);
  Eigen::VectorXd gradient = Eigen::VectorXd::Zero(kPoseSize);
  for (int i = 0; i < kPoseSize; ++i) {
    const double h = 1e-6;
    double plus[kPoseSize], minus[kPoseSize];
    std::copy(pose, pose + kPoseSize, plus);
    std::copy(pose, pose + kPoseSize, minus);
    plus[i] += h, minus[i] -= h;
    Eigen::VectorXd rp, rm;
    fit.Residual(plus, &rp, nullptr);
    fit.Residual(minus, &rm, nullptr);
    const Eigen::VectorXd numeric = (rp - rm) / (2 * h);
    EXPECT_LE((numeric - total.col(i)).norm(), 1e-6 * (1 + numeric.norm())) << "pose " << i;
    gradient[i] = (0.5 * rp.squaredNorm() - 0.5 * rm.squaredNorm()) / (2 * h);
  }
  const Eigen::VectorXd kaufman_gradient = kaufman.transpose() * r;
  EXPECT_LE((kaufman_gradient - gradient).norm(), 1e-6 * (1 + gradient.norm()));
  // The projected cost equals the full cost at the optimal coefficients, and no other
  // coefficients do better.
  Eigen::VectorXd e;
  fit.Error(pose, &e, nullptr);
  const Eigen::VectorXd c = fit.Coefficients(pose, e);
  const double phi = std::pow(fit.SqrtPhi(pose), 2);
  const RowMatrix aw = w.asDiagonal() * a;
  const auto full = [&](const Eigen::VectorXd& x) {
    return phi * (aw * x + e).squaredNorm() + 0.49 * x.squaredNorm();
  };
  EXPECT_NEAR(full(c), r.squaredNorm(), 1e-9 * r.squaredNorm());
  for (int k = 0; k < 5; ++k) {
    Eigen::VectorXd other = c;
    for (int i = 0; i < p_size; ++i) other[i] += 0.01 * g(rng);
    EXPECT_GT(full(other), full(c));
  }
}

std::string ModelPath() { return FACEMVS_MODEL_FILE; }

struct VertexErrors {
  double region_rms_mm = 0, hole_rms_mm = 0, hole_p95_mm = 0;
};

// The scene's true surface in the world frame, for distances to it (metres).
class TrueSurface {
 public:
  TrueSurface(const MorphableModel& m, const Scene& s) {
    for (const auto& t : m.faces) {
      const auto p = [&](int v) {
        const Eigen::Vector3d x =
            s.world_from_model * s.true_shape.segment<3>(3 * v).cast<double>();
        return CgalPoint(x.x(), x.y(), x.z());
      };
      triangles_.emplace_back(p(t[0]), p(t[1]), p(t[2]));
    }
    tree_ = std::make_unique<AabbTree>(triangles_.begin(), triangles_.end());
  }
  double Distance(const Eigen::Vector3d& x) const {
    return std::sqrt(tree_->squared_distance(CgalPoint(x.x(), x.y(), x.z())));
  }

 private:
  std::vector<CgalTriangle> triangles_;
  std::unique_ptr<AabbTree> tree_;
};

// Distance of each fitted vertex of the face region to the true surface, in the world frame
// (mm of the metric subject). Vertex-to-vertex errors would also count sliding along the
// surface, which no measurement of the surface can see: a 3DMM trades global scale against
// face size, so the same surface comes with slightly different vertex positions.
VertexErrors Compare(const MorphableModel& m, const Scene& s, const FitResult& fit, bool refined) {
  const Eigen::VectorXf& shape = refined ? fit.refined_shape : fit.shape;
  const TrueSurface truth(m, s);
  double sq = 0, hole_sq = 0;
  int n = 0, hole_n = 0;
  std::vector<double> hole;
  for (int v : fit.region_vertices) {
    const Eigen::Vector3d fitted = fit.world_from_model * shape.segment<3>(3 * v).cast<double>();
    const double e = truth.Distance(fitted) / s.world_from_model.scale * 1000;
    sq += e * e, ++n;
    if (s.removed_vertex[v]) hole_sq += e * e, ++hole_n, hole.push_back(e);
  }
  std::sort(hole.begin(), hole.end());
  VertexErrors out;
  out.region_rms_mm = std::sqrt(sq / n);
  out.hole_rms_mm = hole_n ? std::sqrt(hole_sq / hole_n) : 0;
  out.hole_p95_mm = hole.empty() ? 0 : hole[hole.size() * 95 / 100];
  return out;
}

class ModelFit : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
    model_ = LoadMorphableModel(ModelPath());
  }
  MorphableModel model_;
};

void Print(const char* what, const Scene& s, const FitResult& fit, const VertexErrors& linear,
           const VertexErrors& refined) {
  std::printf("%s: %zu points, %d matched, %.2f s: linear RMS %.3f mm (hole RMS %.3f, p95 %.3f); "
              "non-rigid RMS %.3f mm (hole RMS %.3f, p95 %.3f); point RMS %.3f -> %.3f mm\n",
              what, s.input.points.vertices.size(), fit.correspondences, fit.seconds,
              linear.region_rms_mm, linear.hole_rms_mm, linear.hole_p95_mm, refined.region_rms_mm,
              refined.hole_rms_mm, refined.hole_p95_mm, 1000 * fit.point_rms,
              1000 * fit.refined_point_rms);
}

TEST_F(ModelFit, RecoversShapeAndFillsTheHole) {
  // A model face with expression, 0.2 mm noise, 20 % of the face region cut out.
  const Scene s = MakeScene(model_, 1.0, 5);
  const FitResult fit = FitMorphableModel(model_, s.input, FitOptions());
  const VertexErrors linear = Compare(model_, s, fit, false);
  const VertexErrors refined = Compare(model_, s, fit, true);
  Print("model face", s, fit, linear, refined);
  EXPECT_LE(linear.region_rms_mm, 1.5);
  EXPECT_LE(refined.region_rms_mm, 0.5);
  EXPECT_LE(refined.hole_p95_mm, 1.5);
  EXPECT_NEAR(fit.world_from_model.scale, 1.0, 0.01);
}

TEST_F(ModelFit, NonRigidRecoversDetailTheModelLacks) {
  // The same with a 1 mm ripple along the normals that no coefficient can express.
  const Scene s = MakeScene(model_, 1.0, 5, 1.0);
  const FitResult fit = FitMorphableModel(model_, s.input, FitOptions());
  const VertexErrors linear = Compare(model_, s, fit, false);
  const VertexErrors refined = Compare(model_, s, fit, true);
  Print("model face + 1 mm ripple", s, fit, linear, refined);
  EXPECT_LE(linear.region_rms_mm, 1.5);
  // Scene draws (seeds 5-10) give 0.37-0.59 mm with the original model, 0.53 here.
  EXPECT_LE(refined.region_rms_mm, 0.6);
  EXPECT_LT(refined.region_rms_mm, 0.9 * linear.region_rms_mm);
}

TEST_F(ModelFit, ConvergesFromAPoorStart) {
  const Scene s = MakeScene(model_, 1.0, 9);
  FitOptions o;
  o.nonrigid = false;
  const FitResult reference = FitMorphableModel(model_, s.input, o);
  // 10 degrees and 2 cm off, at half the scale.
  FitInput poor = s.input;
  Sim3d start = s.world_from_model;
  start.rotation = start.rotation * Eigen::AngleAxisd(10 * M_PI / 180, Eigen::Vector3d(1, 1, 0).normalized());
  start.translation += Eigen::Vector3d(0.02, 0, 0);
  start.scale *= 0.5;
  poor.initial_world_from_model = start;
  const FitResult fit = FitMorphableModel(model_, poor, o);
  double sq = 0;
  for (int v : fit.region_vertices) {
    const Eigen::Vector3d a = fit.world_from_model * fit.shape.segment<3>(3 * v).cast<double>();
    const Eigen::Vector3d b =
        reference.world_from_model * reference.shape.segment<3>(3 * v).cast<double>();
    sq += (a - b).squaredNorm();
  }
  const double rms_mm = std::sqrt(sq / fit.region_vertices.size()) * 1000;
  std::printf("from the poor start: scale %.5f vs %.5f, RMS vertex difference %.4f mm\n",
              fit.world_from_model.scale, reference.world_from_model.scale, rms_mm);
  EXPECT_LE(rms_mm, 0.1);
  EXPECT_NEAR(fit.world_from_model.scale / reference.world_from_model.scale, 1.0, 0.002);
}

// Cameras known up to an unknown factor: the fit recovers the factor and the metric scale of
// random identities. (A 3DMM's identity space holds most of a uniform scaling; without the
// coefficients' Occam factor and world-frame residuals the scale came out 7-8 % high.)
TEST_F(ModelFit, ScaleOfAnUnknownFrame) {
  FitOptions o;
  o.nonrigid = false;
  std::vector<double> absolute;
  for (uint32_t seed : {1u, 2u, 3u, 4u, 5u, 6u}) {
    const FitResult metric = FitMorphableModel(model_, MakeScene(model_, 1.0, seed).input, o);
    const double factor = 0.37 + 0.1 * seed;  // an SfM frame: metres times an unknown factor
    const FitResult scaled = FitMorphableModel(model_, MakeScene(model_, factor, seed).input, o);
    const double recovered = scaled.world_from_model.scale / metric.world_from_model.scale;
    std::printf("seed %u: factor %.3f recovered %.5f (%.3f %%); absolute scale %.4f +- %.4f\n",
                seed, factor, recovered, 100 * (recovered / factor - 1),
                metric.world_from_model.scale, metric.scale_stddev);
    EXPECT_NEAR(recovered / factor, 1.0, 0.01);
    absolute.push_back(std::abs(metric.world_from_model.scale - 1));
  }
  std::sort(absolute.begin(), absolute.end());
  std::printf("absolute metric scale error over 6 identities: median %.1f %%, max %.1f %%\n",
              100 * absolute[absolute.size() / 2], 100 * absolute.back());
  EXPECT_LE(absolute.back(), 0.01);
}

TEST_F(ModelFit, RegularizationDropsOutliersAndFillsHoles) {
  Scene s = MakeScene(model_, 1.0, 11);
  // 300 outliers 5-10 mm off the surface.
  std::mt19937 rng(2);
  std::uniform_real_distribution<float> u(0.005f, 0.010f);
  const size_t n = s.input.points.vertices.size();
  for (size_t i = 0; i < 300; ++i) {
    const size_t k = (i * 7919) % n;
    s.input.points.vertices.push_back(s.input.points.vertices[k] + u(rng) * s.input.points.normals[k]);
    s.input.points.normals.push_back(s.input.points.normals[k]);
  }
  const FitResult fit = FitMorphableModel(model_, s.input, FitOptions());
  RegularizeSummary summary;
  const TriangleMesh out = RegularizeCloud(model_, fit, s.input.points, RegularizeOptions(), &summary);
  ASSERT_EQ(summary.kept.size(), n + 300);
  const int64_t inliers_dropped = std::count(summary.kept.begin(), summary.kept.begin() + n, false);
  const int64_t outliers_dropped = std::count(summary.kept.begin() + n, summary.kept.end(), false);
  // Added points against the true surface.
  const TrueSurface truth(model_, s);
  std::vector<double> added_error;
  for (size_t i = 0; i < out.vertices.size(); ++i) {
    if (!out.prior[i]) continue;
    const Eigen::Vector3f& v = out.vertices[i];
    added_error.push_back(1000 * truth.Distance(v.cast<double>()));
  }
  std::sort(added_error.begin(), added_error.end());
  ASSERT_FALSE(added_error.empty());
  const double p95 = added_error[added_error.size() * 95 / 100];
  std::printf("regularize: %ld in; outliers dropped %ld of 300, inliers dropped %ld of %zu; "
              "%ld added, their distance to the truth median %.3f mm, p95 %.3f mm\n",
              long(summary.input_points), long(outliers_dropped), long(inliers_dropped), n,
              long(summary.added), added_error[added_error.size() / 2], p95);
  EXPECT_GE(outliers_dropped, 270);  // the rest lie over the region's border, left alone
  EXPECT_LE(inliers_dropped, static_cast<int64_t>(n / 1000));
  EXPECT_GE(summary.added, 1000);  // the hole
  EXPECT_LE(p95, 1.5);
  EXPECT_EQ(std::count(out.prior.begin(), out.prior.end(), 1), summary.added);
}

// Data on the narrow face region only, which stops at mid-forehead: the fill reaches up the
// forehead (the model's surface above the region, where it agrees with the data below), and
// what it adds lies on the true surface.
TEST_F(ModelFit, RegularizationFillsTheForeheadAboveTheRegion) {
  const Scene s = MakeScene(model_, 1.0, 12);
  const FitResult fit = FitMorphableModel(model_, s.input, FitOptions());
  const std::vector<uint8_t> forehead = ForeheadVertices(model_, fit.refined_shape, 0.5);
  int above = 0;
  for (int v = 0; v < model_.NumVertices(); ++v)
    above += forehead[v] && !model_.InRegion(fit.region, v);
  ASSERT_GT(above, 50) << "the forehead band above " << fit.region;
  const TrueSurface truth(model_, s);
  // Added points above the brows' line (model frame), and their distance to the truth.
  const auto forehead_fill = [&](const RegularizeOptions& o, std::vector<double>* error) {
    const TriangleMesh out = RegularizeCloud(model_, fit, s.input.points, o, nullptr);
    const Sim3d model_from_world = fit.world_from_model.Inverse();
    double brow_y = 0;
    for (int l = 17; l < 27; ++l)
      brow_y += fit.refined_shape[3 * model_.landmarks_ibug68[l] + 1] / 10;
    int n = 0;
    for (size_t i = 0; i < out.vertices.size(); ++i) {
      if (!out.prior[i]) continue;
      const Eigen::Vector3d v = out.vertices[i].cast<double>();
      if ((model_from_world * v).y() < brow_y + 0.02) continue;  // 2 cm above the brows
      ++n;
      error->push_back(1000 * truth.Distance(v));
    }
    return n;
  };
  RegularizeOptions narrow;
  narrow.fill_forehead = 0;
  std::vector<double> narrow_error, error;
  const int without = forehead_fill(narrow, &narrow_error);
  RegularizeOptions o;
  o.max_fill_distance = 0.01;
  const int with = forehead_fill(o, &error);
  ASSERT_FALSE(error.empty());
  std::sort(error.begin(), error.end());
  std::printf(
      "forehead fill: %d vertices above the %s region; points added 2 cm above the brows: "
      "%d without the forehead, %d with it, their distance to the truth median %.3f mm, "
      "p95 %.3f mm\n",
      above, fit.region.c_str(), without, with, error[error.size() / 2],
      error[error.size() * 95 / 100]);
  EXPECT_EQ(without, 0);
  EXPECT_GE(with, 500);
  EXPECT_LE(error[error.size() / 2], 1.0);
  EXPECT_LE(error[error.size() * 95 / 100], 2.5);
}

TEST_F(ModelFit, BadInput) {
  Scene s = MakeScene(model_, 1.0, 1);
  FitInput bad = s.input;
  bad.landmarks[3].id = 70;
  ExpectErrorContaining([&] { FitMorphableModel(model_, bad, FitOptions()); }, "out of range");
  FitInput few = s.input;
  few.landmarks.resize(20);  // jaw line and 3 eyebrow points only
  ExpectErrorContaining([&] { FitMorphableModel(model_, few, FitOptions()); }, "at least 6");
}

// Metric scale from the model moves every camera set of the workspace, the views `run` held
// out (eval/) too: left behind, they would render the scaled mesh from the old distances.
TEST(FitStage, ScalingMovesTheHeldOutCamerasToo) {
  namespace fs = std::filesystem;
  const fs::path ws = fs::temp_directory_path() / "facemvs_fit_scale_ws";
  fs::remove_all(ws);
  SparseModel model;
  Camera camera;
  camera.camera_id = 1;
  camera.width = 640, camera.height = 480;
  camera.params = {500, 500, 320, 240};
  model.cameras[1] = camera;
  Image image;
  image.image_id = 3, image.name = "a.jpg", image.camera_id = 1;
  image.cam_from_world.translation = Eigen::Vector3d(0.1, -0.2, 0.5);
  model.images[3] = image;
  for (const char* dir : {"sparse", "eval/cameras_all", "eval/cameras_holdout"}) {
    fs::create_directories(ws / dir);
    WriteSparseModelText(model, (ws / dir).string());
  }
  fs::create_directories(ws / "eval/renders");  // no cameras: left alone
  ScaleWorkspace(ws.string(), 2.5);
  for (const char* dir : {"sparse", "eval/cameras_all", "eval/cameras_holdout"}) {
    const SparseModel scaled = ReadSparseModelText((ws / dir).string());
    EXPECT_LT((scaled.images.at(3).ProjectionCenter() - 2.5 * image.ProjectionCenter()).norm(),
              1e-9)
        << dir;
  }
  EXPECT_TRUE(fs::is_empty(ws / "eval/renders"));
  fs::remove_all(ws);
}

}  // namespace
}  // namespace facemvs
