// The fit stage over a workspace: WS/landmarks3d.txt and WS/fused.ply (when present) in;
// WS/fit/fit.json, WS/fit/face_3dmm.obj, WS/fit/landmarks3d_3dmm.txt and
// WS/fused_regularized.ply out; optionally the whole workspace rescaled to metres.
#pragma once

#include <string>

#include "facemvs/morph/fit.h"

namespace facemvs {

struct FitStageOptions {
  std::string workspace;
  std::string model_path;  // the 3DMM (HDF5); empty: $FACEMVS_MODEL, else the shipped model
  FitOptions fit;
  RegularizeOptions regularize;
  bool regularize_cloud = true;
  // "model": rescale cameras, points, depth maps and clouds so that the fitted model has
  // scale 1 (the workspace becomes metric); "none": leave the frame as it is.
  std::string scale_from = "none";
  void Check() const;
};

struct FitStageSummary {
  FitResult fit;
  RegularizeSummary regularize;
  bool used_points = false;
  double applied_scale = 1;  // factor the workspace was multiplied by (1: none)
  double seconds = 0;
};

FitStageSummary RunFitStage(const FitStageOptions& options);

// Multiplies every length of the workspace by `factor`: sparse and dense cameras and points,
// depth maps, 3D landmarks, fused and regularized clouds, the camera sets under eval/.
void ScaleWorkspace(const std::string& workspace, double factor);

}  // namespace facemvs
