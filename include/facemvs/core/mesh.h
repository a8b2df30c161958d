// Triangle meshes and point clouds (a mesh without faces), in metres.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>
#include <string>
#include <vector>

namespace facemvs {

struct TriangleMesh {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<Eigen::Vector3i> faces;
  std::vector<Eigen::Vector3f> normals;   // per vertex; empty or vertices.size()
  std::vector<Eigen::Vector3f> colors;    // per vertex RGB in [0, 1]; empty or vertices.size()
  // Per vertex: 1 where the point comes from the 3DMM prior, not from the photos (PLY
  // property "prior"); empty or vertices.size().
  std::vector<uint8_t> prior;
  std::vector<Eigen::Vector2f> texcoords;  // UV, OBJ convention: v = 0 is the bottom row
  std::vector<Eigen::Vector3i> face_texcoords;  // per face into texcoords; empty or faces.size()
  cv::Mat texture;                              // 8-bit BGR diffuse map, empty if none
  std::string texture_name;                     // file name of the texture when written

  bool HasNormals() const { return !normals.empty(); }
  bool HasColors() const { return !colors.empty(); }
  bool HasTexture() const { return !face_texcoords.empty() && !texture.empty(); }
  bool IsPointCloud() const { return faces.empty(); }

  // Throws if indices are out of range or attribute sizes do not match.
  void Check(const std::string& source = "mesh") const;
  // Area-weighted vertex normals.
  void ComputeVertexNormals();
  double SurfaceArea() const;
  Eigen::AlignedBox3f BoundingBox() const;
};

}  // namespace facemvs
