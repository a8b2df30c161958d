// The landmarks and mask stages over a workspace: WS/images + WS/sparse in,
// WS/landmarks/STEM.txt, WS/landmarks5/STEM.txt, WS/landmarks3d.txt and WS/masks/STEM.png out.
#pragma once

#include <string>
#include <vector>

#include "facemvs/face/camera_check.h"
#include "facemvs/face/landmarks.h"
#include "facemvs/face/masks.h"

namespace facemvs {

struct LandmarksStageOptions {
  std::string workspace;
  // A face capture shows the face in at least this fraction of its photos (and in 3).
  double min_face_fraction = 0.25;
  LandmarkDetectorOptions detector;
  TriangulationOptions triangulation;
  // Fixed cameras (a rig): check each against the other views' landmarks; the result goes to
  // the summary and WORKSPACE/camera_check.json (the caller decides what a moved one means).
  bool check_cameras = false;
  LandmarkCameraCheckOptions camera_check;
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
  std::vector<LandmarkCameraCheck> camera_checks;  // with check_cameras
};

LandmarksSummary RunLandmarksStage(const LandmarksStageOptions& options);

struct MaskStageOptions {
  std::string workspace;
  // The cameras to mask and where the masks go (empty: WS/sparse and WS/masks); held-out views
  // are masked from their cameras and the 3D landmarks of the others.
  std::string sparse_dir, out_dir;
  // Throw when no view gets a mask (no landmarks); false: write empty masks and say so in
  // the summary (the held-out views, which may all look away from the face).
  bool require_any = true;
  FaceMaskOptions mask;
  // With 3D landmarks: views within this yaw of the face get a mask from their projection
  // (the landmark hull; beyond it a profile's hull is no longer the face).
  double max_yaw_deg = 60;
  // The same for the fitted model's face region, which hidden-surface removal keeps right
  // from any side (a view from behind sees none of it): the cheeks of side views then reach
  // depth, fusion and evaluation.
  double model_max_yaw_deg = 120;
  // How far the cheeks reach behind the jaw-line landmarks, as a fraction of the face width
  // (landmark 0 to 16): widens the mask of oblique views.
  double cheek_depth = 0.2;
  // A 3D morphable model (HDF5) with a face region: fitted to the 3D landmarks, its face
  // region rendered into each view (hidden parts removed) replaces the landmark hull. Empty:
  // the hull.
  std::string model_path;
  std::string model_region = "face_narrow";  // falls back to "face"
  // ... and the forehead above it up to this fraction of the nasion-to-chin distance
  // (ForeheadVertices; 0: the region alone).
  double model_forehead = 0.5;
  void Check() const;
};

struct MaskSummary {
  int written = 0;                   // views with a face mask
  bool from_model = false;           // the model's face region, not the landmark hull
  double model_landmark_rms_mm = 0;  // the model fitted to the 3D landmarks
  int landmarks_placed = 0;          // of the 68, not triangulated but placed by the model
};

MaskSummary RunMaskStage(const MaskStageOptions& options);

}  // namespace facemvs
