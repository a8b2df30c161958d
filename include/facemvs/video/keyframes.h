// A walk-around video as a capture: frames analysed at a small size (sharpness, optical-flow
// parallax, the face's yaw from landmarks), blurred frames dropped relative to their
// neighbours, and N keyframes spread evenly over the viewpoint rather than over time, so that
// a stop or a slow stretch of the walk gives no duplicate views and a fast one no gap.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "facemvs/video/video_io.h"

namespace facemvs {

struct KeyframeOptions {
  int frames = 40;          // keyframes to choose
  int analysis_size = 640;  // longer side at which frames are analysed
  // Sharpness (variance of the Laplacian) below this fraction of the median of the frames
  // within +- blur_window_s: blurred. Hand-held video varies by 1.5x from frame to frame;
  // a shaken or smeared stretch is 3x and more below.
  double blur_window_s = 3.0;
  double blur_min_ratio = 0.5;
  // A keyframe must be sharper than the median frame within +- this many seconds.
  double neighbourhood_s = 0.5;
  // A keyframe lies within +- this fraction of the spacing of its target viewpoint (0.25:
  // no gap between keyframes above 1.5x the mean spacing).
  double position_tolerance = 0.25;
  // The face detector runs this often (HOG at the analysis size); 0: never (flow only).
  double face_every_s = 0.25;
  int min_frames = 3;  // fewer usable frames: refused
  void Check() const;
};

struct FrameRecord {
  int64_t index = 0;
  double time_s = 0;
  double sharpness = 0;             // variance of the Laplacian at half the analysis size
  double window_median = 0;         // median sharpness within +- blur_window_s
  double neighbourhood_median = 0;  // within +- neighbourhood_s
  bool blurred = false;
  double flow_px = 0;    // parallax since the previous frame (px off a homography)
  double viewpoint = 0;  // position along the walk (degrees where a face calibrates it)
  bool face = false;     // the face detector ran and found a face
  double yaw_deg = 0;    // the camera's azimuth around the face, where found
};

struct KeyframeSelection {
  VideoInfo info;
  std::vector<FrameRecord> frames;  // every decoded frame
  std::vector<int> chosen;          // indices into frames, in time order
  std::vector<std::string> why;     // per chosen frame
  std::string viewpoint_units;      // "degrees" (face yaw) or "flow pixels"
  int face_checks = 0, faces_found = 0;
  std::vector<std::string> notes;  // one sentence each (a target with no sharp frame...)
  nlohmann::json ToJson() const;
};

// The face's yaw from its 68 landmarks against a 3D model's mean landmarks (PnP).
class FaceYaw {
 public:
  // `model_path`: a 3DMM with an ibug68 landmark list.
  explicit FaceYaw(const std::string& model_path);
  ~FaceYaw();
  // The camera's azimuth around the face (0: frontal, positive: from the face's left, i.e.
  // the camera towards +X of the model), or false when no face is found.
  bool Estimate(const cv::Mat& bgr, double* yaw_deg) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Reads the whole video once. `yaw` may be null (viewpoint from optical flow alone).
KeyframeSelection SelectKeyframes(const std::string& video_path, const KeyframeOptions& options,
                                  const FaceYaw* yaw);

struct FramesStageOptions {
  std::string video_path;
  std::string out_dir;      // keyframes as frame_NNNNNN.jpg (the frame's index)
  std::string frames_json;  // what was kept and why
  std::string model_path;   // face yaw; "" for flow only
  // With a model, a video in which no frame shows a face is refused (one sentence naming
  // --no-model).
  bool require_face = true;
  int jpeg_quality = 95;
  KeyframeOptions keyframes;
  void Check() const;
};

struct FramesSummary {
  int decoded = 0, blurred = 0, chosen = 0;
  double seconds = 0;
};

// Selects keyframes and writes them, and frames.json, atomically.
FramesSummary RunFramesStage(const FramesStageOptions& options);

// The file name of a frame written by the frames stage.
std::string KeyframeName(int64_t index);

}  // namespace facemvs
