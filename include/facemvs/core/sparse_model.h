// A sparse reconstruction as COLMAP stores it: cameras, posed images, 3D points.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <iosfwd>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "facemvs/core/camera.h"
#include "facemvs/core/rigid.h"

namespace facemvs {

struct Point2D {
  Eigen::Vector2d xy = Eigen::Vector2d::Zero();
  int64_t point3D_id = -1;  // -1: not triangulated
};

struct Image {
  int image_id = 0;
  std::string name;
  int camera_id = 0;
  Rigid3d cam_from_world;
  std::vector<Point2D> points2D;

  Eigen::Vector3d ProjectionCenter() const { return cam_from_world.Inverse().translation; }
  // Viewing direction (optical axis) in world coordinates.
  Eigen::Vector3d ViewingDirection() const {
    return cam_from_world.rotation.inverse() * Eigen::Vector3d::UnitZ();
  }
};

struct TrackElement {
  int image_id = 0;
  int point2D_idx = 0;
};

struct Point3D {
  int64_t point3D_id = 0;
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();
  std::array<uint8_t, 3> color{{0, 0, 0}};
  double error = -1;
  std::vector<TrackElement> track;
};

struct SparseModel {
  std::map<int, Camera> cameras;
  std::map<int, Image> images;
  std::map<int64_t, Point3D> points3D;

  const Camera& CameraOf(const Image& image) const;
  // Throws if an image refers to a missing camera or a camera is invalid.
  void Check() const;
};

// Drops these images, their elements of every track, and the points no remaining image sees;
// the remaining images' 2D points that referenced a dropped point lose that reference.
void RemoveImages(const std::set<int>& image_ids, SparseModel* model);

// Head centre (least-squares point nearest to all optical axes) and face direction (towards
// the mean camera) of a capture; false when the axes do not converge on a point.
bool EstimateCaptureFrame(const SparseModel& cameras, Eigen::Vector3d* head_center,
                          Eigen::Vector3d* forward);

// COLMAP text format (cameras.txt, images.txt, points3D.txt). Readers throw facemvs::Error
// naming `source` (a file name) and the line that is malformed.
void ReadCamerasText(std::istream& in, SparseModel* model, const std::string& source = "cameras.txt");
void ReadImagesText(std::istream& in, SparseModel* model, const std::string& source = "images.txt");
void ReadPoints3DText(std::istream& in, SparseModel* model,
                      const std::string& source = "points3D.txt");
void WriteCamerasText(const SparseModel& model, std::ostream& out);
void WriteImagesText(const SparseModel& model, std::ostream& out);
void WritePoints3DText(const SparseModel& model, std::ostream& out);

// A folder holding the three text files.
SparseModel ReadSparseModelText(const std::string& dir);
// Writes the three files atomically, creating `dir`.
void WriteSparseModelText(const SparseModel& model, const std::string& dir);

// COLMAP binary format (cameras.bin, images.bin, points3D.bin), little-endian.
void ReadCamerasBinary(std::istream& in, SparseModel* model, const std::string& source);
void ReadImagesBinary(std::istream& in, SparseModel* model, const std::string& source);
void ReadPoints3DBinary(std::istream& in, SparseModel* model, const std::string& source);
void WriteCamerasBinary(const SparseModel& model, std::ostream& out);
void WriteImagesBinary(const SparseModel& model, std::ostream& out);
void WritePoints3DBinary(const SparseModel& model, std::ostream& out);
SparseModel ReadSparseModelBinary(const std::string& dir);
void WriteSparseModelBinary(const SparseModel& model, const std::string& dir);

// Text or binary, whichever the folder holds (text first).
SparseModel ReadSparseModel(const std::string& dir);

}  // namespace facemvs
