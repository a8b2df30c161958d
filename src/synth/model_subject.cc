// A 3DMM subject for synth: random identity, chosen expressions, procedural skin colour
// placed by the model's landmarks.
#include <cmath>
#include <algorithm>
#include <map>
#include <random>

#include "facemvs/core/error.h"
#include "facemvs/morph/morphable_model.h"
#include "facemvs/synth/synth.h"
#include "noise.h"

namespace facemvs {
namespace {

// Midpoint subdivision (1 -> 4 triangles); original vertices keep their ids.
void Subdivide(TriangleMesh* mesh, std::vector<uint8_t>* face_region) {
  std::map<std::pair<int, int>, int> midpoints;
  const auto midpoint = [&](int a, int b) {
    const auto key = std::minmax(a, b);
    auto it = midpoints.find(key);
    if (it != midpoints.end()) return it->second;
    mesh->vertices.push_back(0.5f * (mesh->vertices[a] + mesh->vertices[b]));
    const int id = static_cast<int>(mesh->vertices.size()) - 1;
    midpoints[key] = id;
    return id;
  };
  std::vector<Eigen::Vector3i> faces;
  std::vector<uint8_t> region;
  for (size_t f = 0; f < mesh->faces.size(); ++f) {
    const Eigen::Vector3i t = mesh->faces[f];
    const int a = midpoint(t[0], t[1]), b = midpoint(t[1], t[2]), c = midpoint(t[2], t[0]);
    faces.insert(faces.end(), {{t[0], a, c}, {t[1], b, a}, {t[2], c, b}, {a, b, c}});
    region.insert(region.end(), 4, (*face_region)[f]);
  }
  mesh->faces = std::move(faces);
  *face_region = std::move(region);
}

float SegmentDistance(const Eigen::Vector3f& p, const Eigen::Vector3f& a, const Eigen::Vector3f& b) {
  const Eigen::Vector3f ab = b - a;
  const float t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-12f), 0.0f, 1.0f);
  return (p - (a + t * ab)).norm();
}

float PolylineDistance(const Eigen::Vector3f& p, const std::vector<Eigen::Vector3f>& lm, int first,
                       int last, bool closed) {
  float d = 1e9f;
  for (int i = first; i < last; ++i) d = std::min(d, SegmentDistance(p, lm[i], lm[i + 1]));
  if (closed) d = std::min(d, SegmentDistance(p, lm[last], lm[first]));
  return d;
}

Eigen::Vector3f SkinColor(const Eigen::Vector3f& p, const std::vector<Eigen::Vector3f>& lm,
                          uint32_t seed) {
  using synth_internal::Fbm;
  const float coarse = Fbm(p, 30.0f, 3, seed);
  const float mid = Fbm(p, 150.0f, 3, seed + 29u);
  const float fine = Fbm(p, 500.0f, 3, seed + 17u);
  Eigen::Vector3f c(0.78f, 0.58f, 0.48f);
  c *= 0.8f + 0.25f * coarse;
  c *= 0.65f + 0.5f * fine * (0.5f + mid);
  if (lm.empty()) return c;
  const auto weight = [](float d, float sigma) { return std::exp(-0.5f * d * d / (sigma * sigma)); };
  const float brow = weight(std::min(PolylineDistance(p, lm, 17, 21, false),
                                     PolylineDistance(p, lm, 22, 26, false)),
                            0.003f);
  c = c * (1 - 0.7f * brow) + brow * 0.12f * Eigen::Vector3f(0.3f, 0.2f, 0.1f);
  const float lips = weight(std::min(PolylineDistance(p, lm, 48, 59, true),
                                     PolylineDistance(p, lm, 60, 67, true)),
                            0.004f);
  c = c.cwiseProduct(Eigen::Vector3f(1.0f, 1.0f - 0.4f * lips, 1.0f - 0.3f * lips));
  const float eyes = weight(std::min(PolylineDistance(p, lm, 36, 41, true),
                                     PolylineDistance(p, lm, 42, 47, true)),
                            0.0025f);
  c *= 1.0f - 0.5f * eyes;
  return c.cwiseMax(0.0f).cwiseMin(1.0f);
}

}  // namespace

void ModelSubjectOptions::Check() const {
  if (model_path.empty()) ThrowError("A model subject needs --model.");
  if (subdivisions < 0 || subdivisions > 3) ThrowError("Subdivisions must be 0 to 3.");
}

SynthSubject MakeModelSubject(const ModelSubjectOptions& options) {
  options.Check();
  const MorphableModel model = LoadMorphableModel(options.model_path);
  if (model.landmarks_ibug68.size() != 68) {
    ThrowError("Morphable model '", options.model_path, "' has no landmarks/ibug68 dataset.");
  }
  std::mt19937 rng(options.identity_seed);
  std::normal_distribution<float> gauss;
  Eigen::VectorXf alpha(model.NumIdentityModes());
  for (int i = 0; i < alpha.size(); ++i) alpha[i] = gauss(rng);
  Eigen::VectorXf shape = model.Shape(alpha, Eigen::VectorXf());
  nlohmann::json expressions = nlohmann::json::object();
  for (const auto& [name, w] : options.expressions) {
    model.AddBlendshape(name, w, &shape);
    expressions[name] = w;
  }

  SynthSubject subject;
  subject.mesh = model.ToMesh(shape);
  // face_narrow: the face without the neck and scalp that "face" also holds.
  const char* kRegion = model.regions.count("face_narrow") ? "face_narrow" : "face";
  subject.face_region.resize(model.faces.size());
  for (size_t f = 0; f < model.faces.size(); ++f) {
    const auto& t = model.faces[f];
    subject.face_region[f] =
        model.InRegion(kRegion, t[0]) && model.InRegion(kRegion, t[1]) && model.InRegion(kRegion, t[2]);
  }
  std::vector<Eigen::Vector3f> landmarks;
  nlohmann::json landmarks_json = nlohmann::json::array();
  for (int id : model.landmarks_ibug68) {
    const Eigen::Vector3f p = shape.segment<3>(3 * id);
    landmarks.push_back(p);
    landmarks_json.push_back({p.x(), p.y(), p.z()});
  }
  for (int s = 0; s < options.subdivisions; ++s) Subdivide(&subject.mesh, &subject.face_region);
  subject.mesh.ComputeVertexNormals();
  subject.mesh.colors.resize(subject.mesh.vertices.size());
  for (size_t v = 0; v < subject.mesh.vertices.size(); ++v) {
    subject.mesh.colors[v] =
        SkinColor(subject.mesh.vertices[v], landmarks, options.identity_seed + 11u);
  }
  subject.description = "3DMM " + options.model_path;
  subject.head_center = EstimateHeadCenter(subject.mesh);
  // What changes between shots: a blink, breathing (the jaw drops a little, the cheeks fill).
  // Weight 1 is a full blink, a fifth of jawOpen, half a cheek puff.
  const std::vector<std::vector<std::pair<const char*, float>>> changes = {
      {{"eyeBlink_L", 1.0f}, {"eyeBlink_R", 1.0f}},
      {{"jawOpen", 0.2f}},
      {{"cheekPuff_L", 0.5f}, {"cheekPuff_R", 0.5f}}};
  for (const auto& change : changes) {
    Eigen::VectorXf delta = Eigen::VectorXf::Zero(shape.size());
    bool known = true;
    for (const auto& [name, w] : change) {
      known &= std::find(model.blendshape_names.begin(), model.blendshape_names.end(), name) !=
               model.blendshape_names.end();
      if (known) model.AddBlendshape(name, w, &delta);
    }
    if (!known) continue;
    // Subdivided the same way as the mesh: midpoints of displacements.
    TriangleMesh moved = model.ToMesh(delta);
    std::vector<uint8_t> unused(moved.faces.size(), 0);
    for (int k = 0; k < options.subdivisions; ++k) Subdivide(&moved, &unused);
    subject.shape_changes.push_back(moved.vertices);
  }
  std::vector<float> alpha_values(alpha.data(), alpha.data() + alpha.size());
  subject.truth = {{"model", options.model_path},
                   {"identity_seed", options.identity_seed},
                   {"identity_coefficients", alpha_values},
                   {"expressions", expressions},
                   {"landmarks3d", landmarks_json},
                   {"landmark_vertex_ids", model.landmarks_ibug68},
                   {"subdivisions", options.subdivisions}};
  return subject;
}

}  // namespace facemvs
