// `facemvs run`: every stage in order over one workspace, resumable (a stage whose outputs
// are newer than its inputs, with the same options, is skipped), with held-out views kept
// out of every reconstruction stage and used only for evaluation.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "facemvs/sfm/face_sfm.h"

namespace facemvs {

struct RunOptions {
  // The photos: a folder, or a walk-around video (keyframes chosen by the frames stage).
  std::string images_dir;
  int video_frames = 40;  // keyframes taken from a video
  std::string workspace;
  std::string calibration_dir;  // chessboard photos: calibrate first, then hold intrinsics
  std::string camera_json;      // or a calibration from earlier
  // colmap (structure from motion) | import | a rig: an earlier workspace or a COLMAP model
  // whose fixed cameras this capture's photos take by name (no structure from motion; each
  // camera checked against the capture's own landmarks and features).
  std::string cameras_from = "colmap";
  std::string import_path;      // with import: a COLMAP model folder or a transforms.json
  std::string model_path;  // 3DMM; empty: $FACEMVS_MODEL, else the shipped one; "none": no model
  // With colmap: auto (face-aware recovery when COLMAP registers too few photos and a model
  // is given), colmap, or landmarks (face-aware recovery only); see SfmOptions::init.
  std::string sfm_init = "auto";
  // The face-aware recovery's change of expression between shots, and the share by which it
  // must lower the adjustment's cost to be kept (see FaceSfmOptions).
  double expression_change = FaceSfmOptions().expression_change;
  double min_expression_gain = FaceSfmOptions().min_expression_gain;
  int holdout = 0;              // every K-th view (by name) only for evaluation; 0: none
  std::string from_stage, to_stage;  // run only this range (earlier outputs must exist)
  bool force = false;           // rerun stages even when their outputs are up to date
  std::string reference_mesh;   // ground truth for geometry figures (optional)
  // The reference's cameras (COLMAP text): the reconstruction is aligned to them by a
  // similarity of the camera centres before measuring (structure from motion has its own
  // frame and scale). Empty: the reference lives in the workspace's frame.
  std::string reference_cameras;
  std::string eval_masks_dir;   // masks for image figures (default: the render's coverage)
  int max_image_size = 1600;
  // The model's region the depth maps are computed on (the masks stage; the held-out views
  // are measured on face_narrow and its forehead whatever this is). "face" adds the sides,
  // ears, neck and scalp: on 10 realistic photos of the scan the side views then reach the
  // strip along the jaw that the frontal view's face ends in: mesh recall at 1 mm 0.836 ->
  // 0.857, held-out coverage 87.7 -> 90.9 %, depth 37 -> 57 s; the demo 0.903 -> 0.978.
  std::string depth_mask_region = "face";
  // The facemvs binary. When set, the mesh stage runs as a child process: CGAL's advancing
  // front orders some of its work by memory address, so the same cloud meshed in a process
  // whose heap earlier stages have used can come out differently; a fresh process started
  // inside the workspace (so a longer path allocates nothing more) makes a resumed run's mesh
  // identical to an uninterrupted one's, wherever the workspace lives.
  std::string executable;
  void Check() const;
  void CheckExpression() const;  // the two expression options only (batch checks them too)
  bool IsVideo() const;
  bool IsRig() const;
  // The folder of photos the cameras stage reads: images_dir, or WS/frames for a video.
  std::string PhotosDir() const;
};

struct StageStatus {
  std::string name;
  std::string status;  // ran | up to date | skipped: REASON
  double seconds = 0;
};

struct RunSummary {
  std::vector<StageStatus> stages;
  nlohmann::json report;
  std::string report_path;
};

// The stage names in order, and a line per stage saying what it makes (for `run --help`);
// both from the one table of stages in run.cc.
const std::vector<std::string>& PipelineStages();
std::string PipelineStagesHelp();

RunSummary RunPipeline(const RunOptions& options);

// The status of `stage` in a summary ("" when it is not there).
std::string StatusOfStage(const RunSummary& summary, const std::string& stage);

}  // namespace facemvs
