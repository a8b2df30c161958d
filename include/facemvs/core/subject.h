// What a capture is of, from its cameras and sparse points alone (never from the dense
// reconstruction that is measured): the part of the scene that most cameras frame, without
// a table or floor that reaches beyond it.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "facemvs/core/sparse_model.h"

namespace facemvs {

// The cameras' image rectangles, for counting how many frame a point.
class Frusta {
 public:
  explicit Frusta(const SparseModel& model);
  // Fraction of the cameras that see the point in front of them and inside their image.
  double Fraction(const Eigen::Vector3d& point_in_world) const;
  int size() const { return static_cast<int>(cameras_.size()); }

 private:
  struct Pinhole {
    Eigen::Matrix3d k, r;
    Eigen::Vector3d t;
    int width, height;
  };
  std::vector<Pinhole> cameras_;
};

struct SubjectOptions {
  // A point is of the subject when at least this fraction of the cameras frames it: a
  // walk-around frames its subject in every photo, the room behind it in a few.
  double min_frustum_fraction = 0.5;
  // A plane holding at least this fraction of those points (within plane_tolerance times the
  // points' spread) is the support; it, 3 tolerances above it, and what lies beyond it are not
  // the subject.
  double min_plane_fraction = 0.1;
  double plane_tolerance = 0.05;
  // Points less than this many tolerances above the plane are the plane's.
  double cut_tolerances = 3;
  // A support no wider than 1.5x what stands on it (a board under an object) stays with the
  // subject, for the depth stage to match it too; false: it goes (the subject's own outline,
  // for its masks).
  bool keep_narrow_support = true;
  void Check() const;
};

// The model's sparse points that belong to the subject (ids of model.points3D): framed by
// most cameras and off a support plane wider than the subject. A board under an object
// stays unless keep_narrow_support is off.
std::vector<int64_t> SubjectPointIds(const SparseModel& model, const SubjectOptions& options);

}  // namespace facemvs
