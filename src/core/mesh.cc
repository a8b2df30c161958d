#include "facemvs/core/mesh.h"

#include <Eigen/Geometry>

#include "facemvs/core/error.h"

namespace facemvs {

void TriangleMesh::Check(const std::string& source) const {
  const int nv = static_cast<int>(vertices.size());
  const int nt = static_cast<int>(texcoords.size());
  if (!normals.empty() && static_cast<int>(normals.size()) != nv) {
    ThrowError(source, ": ", normals.size(), " normals for ", nv, " vertices.");
  }
  if (!prior.empty() && static_cast<int>(prior.size()) != nv) {
    ThrowError(source, ": ", prior.size(), " prior flags for ", nv, " vertices.");
  }
  if (!colors.empty() && static_cast<int>(colors.size()) != nv) {
    ThrowError(source, ": ", colors.size(), " colours for ", nv, " vertices.");
  }
  if (!face_texcoords.empty() && face_texcoords.size() != faces.size()) {
    ThrowError(source, ": ", face_texcoords.size(), " texture faces for ", faces.size(),
               " faces.");
  }
  for (size_t f = 0; f < faces.size(); ++f) {
    for (int c = 0; c < 3; ++c) {
      if (faces[f][c] < 0 || faces[f][c] >= nv) {
        ThrowError(source, ": face ", f, " refers to vertex ", faces[f][c] + 1, " but there are ",
                   nv, " vertices; the file is corrupt.");
      }
      if (!face_texcoords.empty() && (face_texcoords[f][c] < 0 || face_texcoords[f][c] >= nt)) {
        ThrowError(source, ": face ", f, " refers to texture coordinate ",
                   face_texcoords[f][c] + 1, " but there are ", nt, "; the file is corrupt.");
      }
    }
  }
}

void TriangleMesh::ComputeVertexNormals() {
  std::vector<Eigen::Vector3f> n(vertices.size(), Eigen::Vector3f::Zero());
  for (const auto& f : faces) {
    const Eigen::Vector3f fn =
        (vertices[f[1]] - vertices[f[0]]).cross(vertices[f[2]] - vertices[f[0]]);
    for (int c = 0; c < 3; ++c) n[f[c]] += fn;  // length = 2 * area: area weighting
  }
  for (auto& v : n) {
    const float len = v.norm();
    v = len > 0 ? Eigen::Vector3f(v / len) : Eigen::Vector3f(0, 0, 1);
  }
  normals = std::move(n);
}

double TriangleMesh::SurfaceArea() const {
  double area = 0;
  for (const auto& f : faces) {
    area += 0.5 * (vertices[f[1]] - vertices[f[0]])
                      .cast<double>()
                      .cross((vertices[f[2]] - vertices[f[0]]).cast<double>())
                      .norm();
  }
  return area;
}

Eigen::AlignedBox3f TriangleMesh::BoundingBox() const {
  Eigen::AlignedBox3f box;
  for (const auto& v : vertices) box.extend(v);
  return box;
}

}  // namespace facemvs
