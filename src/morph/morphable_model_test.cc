#include "facemvs/morph/morphable_model.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "expect_error.h"

namespace facemvs {
namespace {

std::string ModelPath() { return std::string(FACEMVS_SHARED_DIR) + "/models/ict_face_light.h5"; }

TEST(MorphableModel, LoadsIctFaceModelLight) {
  if (!FileExists(ModelPath())) GTEST_SKIP() << "shared model not found at " << ModelPath();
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

}  // namespace
}  // namespace facemvs
