// A 3D Morphable Model in the Basel Face Model 2017 HDF5 layout (ICT Face Model Light ships in
// it). Shape = mean + U_id (sigma_id * alpha) + U_exp (sigma_exp * beta) [+ blendshapes],
// alpha, beta ~ N(0, I). Blanz & Vetter, "A Morphable Model for the Synthesis of 3D Faces",
// SIGGRAPH 1999; Gerig et al., "Morphable Face Models - An Open Framework", FG 2018.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "facemvs/core/mesh.h"

namespace facemvs {

struct MorphableModelOptions {
  // Modes kept from the file; -1 keeps all.
  int max_identity_modes = -1;
  int max_expression_modes = -1;
  void Check() const;
};

// The vertex regions a model file may hold (regions/NAME, a [first, last) id range): "face"
// (with the sides, ears, neck and scalp), "face_narrow" (without them), "head_and_neck".
inline constexpr std::array<const char*, 3> kModelRegionNames = {"face", "face_narrow",
                                                                 "head_and_neck"};
inline bool IsModelRegionName(const std::string& name) {
  return std::find(kModelRegionNames.begin(), kModelRegionNames.end(), name) !=
         kModelRegionNames.end();
}

struct MorphableModel {
  Eigen::VectorXf shape_mean;          // 3N, metres
  Eigen::MatrixXf shape_basis;         // 3N x K, orthonormal columns
  Eigen::VectorXf shape_variance;      // K
  Eigen::VectorXf expression_mean;     // 3N (may be zero)
  Eigen::MatrixXf expression_basis;    // 3N x E
  Eigen::VectorXf expression_variance; // E
  Eigen::MatrixXf blendshape_deltas;   // B x 3N (optional: empty when absent)
  std::vector<std::string> blendshape_names;
  std::vector<Eigen::Vector3i> faces;
  std::vector<int> landmarks_ibug68;  // 68 vertex ids in dlib's order (optional)
  std::map<std::string, std::pair<int, int>> regions;  // name -> [first, last) vertex ids

  int NumVertices() const { return static_cast<int>(shape_mean.size() / 3); }
  int NumIdentityModes() const { return static_cast<int>(shape_basis.cols()); }
  int NumExpressionModes() const { return static_cast<int>(expression_basis.cols()); }

  // Vertex positions (3N) for identity coefficients `alpha` (size <= K, rest zero) and
  // expression PCA coefficients `beta` (size <= E).
  Eigen::VectorXf Shape(const Eigen::VectorXf& alpha, const Eigen::VectorXf& beta) const;
  // Adds blendshape `name` with weight `w` to `shape`; throws for unknown names.
  void AddBlendshape(const std::string& name, float w, Eigen::VectorXf* shape) const;
  // A mesh of the model topology with the given vertex positions.
  TriangleMesh ToMesh(const Eigen::VectorXf& shape) const;
  // True if vertex v lies in region `name` (false for unknown regions).
  bool InRegion(const std::string& name, int v) const;
};

// The forehead: vertices of the model's "face" region (all of them when it has none) above
// the brows by up to `height_fraction` of the nasion-to-chin distance, between the brows'
// outer ends and in front of the head, for `shape` (3N). Narrow face regions stop at
// mid-forehead, where the skin goes on to the hairline. Per vertex; all zero when the model
// has no ibug68 landmarks.
std::vector<uint8_t> ForeheadVertices(const MorphableModel& model, const Eigen::VectorXf& shape,
                                      double height_fraction);

// Throws facemvs::Error naming the file and the missing or malformed dataset.
MorphableModel LoadMorphableModel(const std::string& path,
                                  const MorphableModelOptions& options = MorphableModelOptions());

// The face model that ships with facemvs (ICT Face Model Light, packed by
// scripts/pack_model.py): PREFIX/share/facemvs beside an installed binary, else the source
// tree's models/ folder; "" when neither exists.
std::string ShippedModelPath();

// The model a command uses: `requested` when given ("none": no model, returns ""), else
// $FACEMVS_MODEL ("none" there too), else the shipped model. Throws when a named file is
// missing.
std::string ResolveModelPath(const std::string& requested);

}  // namespace facemvs
