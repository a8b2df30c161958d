// Rigid alignment of the views' depth maps to one another (point-to-plane ICP, Chen & Medioni
// 1992, in the multi-view form of Pulli, "Multiview registration for large data sets", 3DIM
// 1999). A person sways and breathes between shots: against the room the cameras are right,
// against the face they are a millimetre off. The corrections move each view to where the
// others see the subject, and take up small errors of the cameras as well.
#pragma once

#include <map>
#include <vector>

#include "facemvs/core/rigid.h"
#include "facemvs/core/sparse_model.h"

namespace facemvs {

struct ViewCloud {
  std::vector<Eigen::Vector3d> points;   // camera coordinates
  std::vector<Eigen::Vector3d> normals;  // camera coordinates, unit
};

struct ViewAlignmentOptions {
  // Gauss-Newton sweeps. 3 rather than 6 (the corrections are hundredths of a degree): on the
  // shared scan, 24 views 800x600, fused accuracy median 0.057 -> 0.053 mm in half the time
  // (1.3 s less); realistic scan 0.311 -> 0.307 mm; a realistic identity's views against the
  // subject 0.0888 -> 0.0887 degrees.
  int iterations = 3;
  // Pairs farther apart than this many times the clouds' median nearest-neighbour distance
  // and beyond 3 robust deviations of the residuals are left out.
  double max_distance_spacings = 10;
  // A correction larger than this (the subject left the frame, a camera is wrong) is not
  // applied: the view keeps its pose.
  double max_rotation_deg = 3;
  double max_translation_fraction = 0.05;  // of the view's median depth
  // A view with more points asks for the partners of every k-th only, k the least that keeps
  // it within this (0: all); all stay partners. The search is the cost. At 20,000 the shared
  // scan's fused accuracy stayed 0.068 mm (0.069) in 4.2 s against 7.2, and a swaying
  // realistic capture's 0.32 mm (0.33); in the unit test's six views 4,000 left 0.13 mm of
  // error, 10,000 0.05.
  int max_points_per_view = 20000;
  void Check() const;
};

struct ViewAlignmentSummary {
  int views = 0, aligned = 0;
  size_t points = 0;  // all views' points whose partners were sought
  double rotation_median_deg = 0, translation_median = 0;  // of the corrections applied
  double residual_before = 0, residual_after = 0;          // median point-to-plane distance
};

// Corrections world_from_world per image id: view v's points belong at correction * (its
// world points). Views without a cloud get the identity. The mean correction is removed, so
// the frame stays where the cameras put it.
std::map<int, Rigid3d> AlignViews(const SparseModel& model, const std::map<int, ViewCloud>& clouds,
                                  const ViewAlignmentOptions& options,
                                  ViewAlignmentSummary* summary = nullptr);

}  // namespace facemvs
