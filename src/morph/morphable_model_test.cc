#include "facemvs/morph/morphable_model.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <random>

#include "expect_error.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {
namespace {

std::string ModelPath() { return FACEMVS_MODEL_FILE; }

TEST(MorphableModel, LoadsIctFaceModelLight) {
  ASSERT_TRUE(FileExists(ModelPath())) << "the shipped model is missing: " << ModelPath();
  const MorphableModel model = LoadMorphableModel(ModelPath());
  EXPECT_EQ(model.NumVertices(), 11248);
  EXPECT_EQ(model.NumIdentityModes(), 100);
  EXPECT_EQ(model.NumExpressionModes(), 57);
  EXPECT_EQ(model.landmarks_ibug68.size(), 68u);
  EXPECT_EQ(model.blendshape_names.size(), 57u);
  // Orthonormal basis columns.
  const Eigen::MatrixXf gram = model.shape_basis.transpose() * model.shape_basis;
  EXPECT_LT((gram - Eigen::MatrixXf::Identity(100, 100)).cwiseAbs().maxCoeff(), 1e-3);
  // A face is about 15 cm wide: metres.
  const TriangleMesh mean = model.ToMesh(model.shape_mean);
  const Eigen::Vector3f size = mean.BoundingBox().sizes();
  EXPECT_GT(size.x(), 0.1f);
  EXPECT_LT(size.x(), 0.4f);
  // One identity standard deviation moves vertices by millimetres, not metres.
  Eigen::VectorXf alpha = Eigen::VectorXf::Zero(1);
  alpha[0] = 1;
  const Eigen::VectorXf moved = model.Shape(alpha, Eigen::VectorXf());
  const float rms = std::sqrt((moved - model.shape_mean).squaredNorm() / model.NumVertices());
  EXPECT_GT(rms, 1e-4f);
  EXPECT_LT(rms, 0.05f);
  const MorphableModel few = LoadMorphableModel(ModelPath(), {20, 10});
  EXPECT_EQ(few.NumIdentityModes(), 20);
  EXPECT_EQ(few.NumExpressionModes(), 10);
}

TEST(MorphableModel, ClearErrors) {
  EXPECT_THROW(LoadMorphableModel("/nonexistent/model.h5"), Error);
  const std::string not_h5 =
      (std::filesystem::temp_directory_path() / "facemvs_not_a_model.h5").string();
  WriteFileAtomic(not_h5, "hello");
  ExpectErrorContaining([&] { LoadMorphableModel(not_h5); }, "not an HDF5 file");
}

// The shipped copy (scripts/pack_model.py: 13 mantissa bits of the bases, deflate) against
// the original: the same topology, landmarks, regions, means and variances, and faces within
// micrometres wherever the coefficients go.
TEST(MorphableModel, ShippedModelMatchesTheOriginal) {
  const std::string original = std::string(FACEMVS_SHARED_DIR) + "/models/ict_face_light.h5";
  if (!FileExists(original)) GTEST_SKIP() << "the original model is not at " << original;
  EXPECT_LE(std::filesystem::file_size(ModelPath()), 15'000'000u);  // issue 16's budget
  const MorphableModel a = LoadMorphableModel(original), b = LoadMorphableModel(ModelPath());
  EXPECT_EQ(a.faces, b.faces);
  EXPECT_EQ(a.landmarks_ibug68, b.landmarks_ibug68);
  EXPECT_EQ(a.regions, b.regions);
  EXPECT_EQ(a.blendshape_names, b.blendshape_names);
  EXPECT_EQ(a.shape_mean, b.shape_mean);
  EXPECT_EQ(a.expression_mean, b.expression_mean);
  EXPECT_EQ(a.shape_variance, b.shape_variance);
  EXPECT_EQ(a.expression_variance, b.expression_variance);
  EXPECT_LT((a.blendshape_deltas - b.blendshape_deltas).cwiseAbs().maxCoeff(), 3e-6f);
  std::mt19937 rng(5);
  std::normal_distribution<float> normal;
  double identity_um = 0, expression_um = 0;
  for (int draw = 0; draw < 10; ++draw) {
    Eigen::VectorXf alpha(a.NumIdentityModes()), beta(a.NumExpressionModes());
    for (int i = 0; i < alpha.size(); ++i) alpha[i] = 3 * normal(rng);
    for (int i = 0; i < beta.size(); ++i) beta[i] = 3 * normal(rng);
    const auto worst = [](const Eigen::VectorXf& x, const Eigen::VectorXf& y) {
      return 1e6 * (x - y).reshaped(3, x.size() / 3).colwise().norm().maxCoeff();
    };
    const Eigen::VectorXf none = Eigen::VectorXf::Zero(0);
    identity_um = std::max(identity_um, double(worst(a.Shape(alpha, none), b.Shape(alpha, none))));
    expression_um =
        std::max(expression_um, double(worst(a.Shape(none, beta), b.Shape(none, beta))));
  }
  std::printf("shipped model: worst vertex error %.1f um (identity, 3 sd), %.1f um (expression)\n",
              identity_um, expression_um);
  EXPECT_LT(identity_um, 10);
  EXPECT_LT(expression_um, 40);
}

TEST(MorphableModel, ModelPathResolution) {
  ASSERT_FALSE(ShippedModelPath().empty());
  EXPECT_TRUE(std::filesystem::equivalent(ShippedModelPath(), ModelPath()));
  unsetenv("FACEMVS_MODEL");
  EXPECT_EQ(ResolveModelPath(""), ShippedModelPath());
  EXPECT_EQ(ResolveModelPath("none"), "");
  EXPECT_EQ(ResolveModelPath(ModelPath()), ModelPath());
  ExpectErrorContaining([] { ResolveModelPath("/nonexistent/model.h5"); }, "/nonexistent/model.h5");
  setenv("FACEMVS_MODEL", "none", 1);
  EXPECT_EQ(ResolveModelPath(""), "");
  EXPECT_EQ(ResolveModelPath(ModelPath()), ModelPath());  // the flag wins
  setenv("FACEMVS_MODEL", "/nonexistent/env.h5", 1);
  ExpectErrorContaining([] { ResolveModelPath(""); }, "/nonexistent/env.h5");
  unsetenv("FACEMVS_MODEL");
}

}  // namespace
}  // namespace facemvs
