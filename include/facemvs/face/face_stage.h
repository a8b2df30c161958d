// The landmarks and mask stages over a workspace: WS/images + WS/sparse in,
// WS/landmarks/STEM.txt, WS/landmarks5/STEM.txt, WS/landmarks3d.txt and WS/masks/STEM.png out.
#pragma once

#include <string>
#include <vector>

#include "facemvs/face/landmarks.h"
#include "facemvs/face/masks.h"

namespace facemvs {

struct LandmarksStageOptions {
  std::string workspace;
  LandmarkDetectorOptions detector;
  TriangulationOptions triangulation;
  void Check() const;
};

struct LandmarksSummary {
  int images = 0;
  std::vector<std::string> detected, no_face;
  std::vector<std::string> recovered;  // fitted from the 3D landmarks' projection
  std::vector<std::string> several_faces;  // views where more than one face was found
  std::vector<std::string> reselected;     // ... where the largest was not the subject
  int landmarks3d = 0;
  double rms_px = 0;  // over all triangulated landmarks and their views
};

LandmarksSummary RunLandmarksStage(const LandmarksStageOptions& options);

struct MaskStageOptions {
  std::string workspace;
  FaceMaskOptions mask;
  // With 3D landmarks: views within this yaw of the face get a mask from their projection.
  double max_yaw_deg = 60;
  void Check() const;
};

// Returns the number of masks written (views with landmarks).
int RunMaskStage(const MaskStageOptions& options);

}  // namespace facemvs
