// Synthetic captures with ground truth: a subject rendered from cameras on an arc around the
// head, the true cameras as a COLMAP model, true depth maps and masks, and chessboard photos
// taken with the same lens.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "facemvs/core/mesh.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/render/renderer.h"

namespace facemvs {

enum class SynthBackground { kPlain, kClutter };

// What makes a photo real rather than a render, each effect off by default. The truth (mesh,
// cameras) stays exact; depth maps and masks follow what each photo shows.
struct PhotoRealism {
  // Skin's specular lobe (Blinn-Phong with a normalised exponent, Schlick's Fresnel), white,
  // moving with the camera; roughness varies over the surface by a noise map.
  double specular = 0;
  double roughness = 0.35;
  double roughness_variation = 0.4;
  // Subsurface scattering's soft look: wrap lighting this wide for red, narrower for green and
  // blue (0: Lambert).
  double subsurface = 0;
  // A room's light (key with shadows, fill, ceiling, window, sky) instead of one lamp.
  bool environment = false;
  double white_balance_jitter = 0;  // per-photo channel gains 1 +- jitter
  double vignetting = 0;            // brightness lost at the image corners (0.3: 30 %)
  double defocus_max_px = 0;        // per-photo Gaussian blur sigma in [0.25, max] px
  double shot_noise = 0;            // signal-dependent noise variance per unit signal
  int jpeg_quality_min = 0, jpeg_quality_max = 0;  // JPEG quality per photo (0: PNG)
  double motion_px = 0;             // the subject moves up to this many pixels between shots
  // Shape change between shots: 3DMM subjects blink and breathe with blendshape weights up to
  // this; meshes deform smoothly by up to this many millimetres.
  double expression_jitter = 0;
  // JPEGs carry the lens's focal length in Exif as a phone writes it: the 35 mm equivalent in
  // whole millimetres (up to 1 % off the true one).
  bool exif_focal = false;
  bool Any() const;
  void Check() const;
  nlohmann::json ToJson() const;
};

struct SynthOptions {
  std::string out_dir;
  int views = 24;
  double arc_deg = 180;               // around the vertical axis through the head, centred on +Z
  double elevation_jitter_deg = 10;   // uniform in +-jitter
  double distance = 0.6;              // camera to head centre, metres
  int width = 800;
  int height = 600;
  double hfov_deg = 40;
  double k1 = 0, k2 = 0;              // radial distortion of the lens
  double noise_sigma = 0;             // Gaussian pixel noise, in [0, 1] units
  double exposure_jitter = 0;         // per-view gain uniform in 1 +- jitter
  double blur_sigma = 0;              // Gaussian blur in pixels
  // Each pixel of a photo or video frame is the mean of supersample x supersample samples
  // over its area, as a sensor's pixel integrates the light on it (1: one sample at its
  // centre, a staircase along every outline). The truth (depth maps, masks) is sampled at the
  // pixel centres either way.
  int supersample = 2;
  SynthBackground background = SynthBackground::kPlain;
  uint32_t seed = 0;
  int calibration_views = 15;         // chessboard photos (0: none)
  int board_columns = 9, board_rows = 6;  // inner corners
  double board_square = 0.024;        // metres
  RenderOptions lighting;
  PhotoRealism realism;
  // A fixed rig: the cameras of this COLMAP model (one camera shared by every image, names
  // kept) instead of cameras placed on the arc around this subject's head; the views, size,
  // field of view and distortion come from it.
  std::string rig_cameras;

  // The plausible mix of --realistic: every PhotoRealism effect, exposure jitter, read noise
  // and a room behind the subject.
  void MakeRealistic();
  void Check() const;
  nlohmann::json ToJson() const;
};

// What is rendered: a mesh with texture or vertex colours, in metres, +Y up, face towards +Z.
struct SynthSubject {
  TriangleMesh mesh;
  std::string description;
  Eigen::Vector3d head_center = Eigen::Vector3d::Zero();
  std::vector<uint8_t> face_region;  // per face: 1 if in the face region (optional)
  // Per-vertex displacements at unit weight that a shot may add (blinks, breathing); the
  // truth is the mesh without them.
  std::vector<std::vector<Eigen::Vector3f>> shape_changes;
  nlohmann::json truth = nlohmann::json::object();  // subject-specific truth (coefficients...)
};

// A mesh file (OBJ with texture, or OBJ/PLY with vertex colours); throws for meshes with
// neither UVs nor colours or a missing texture.
SynthSubject LoadMeshSubject(const std::string& path);
// The built-in procedural head.
SynthSubject MakeBuiltinSubject();

struct ModelSubjectOptions {
  std::string model_path;
  uint32_t identity_seed = 0;
  std::vector<std::pair<std::string, float>> expressions;  // blendshape name, weight
  int subdivisions = 2;  // midpoint subdivisions: finer vertex colours for stereo
  void Check() const;
};
// A random identity of the 3DMM with a procedural skin; truth holds the coefficients and the
// 68 true 3D landmarks.
SynthSubject MakeModelSubject(const ModelSubjectOptions& options);

// The head centre guessed from a bust: below the top of the head, centred on the upper part.
Eigen::Vector3d EstimateHeadCenter(const TriangleMesh& mesh);

// Cameras on the arc (what synth renders from).
SparseModel MakeArcCameras(const SynthOptions& options, const Eigen::Vector3d& head_center);
// The rig's cameras (options.rig_cameras), without its points.
SparseModel ReadRigCameras(const SynthOptions& options);

struct SynthSummary {
  int views = 0;
  int calibration_views = 0;
  double seconds = 0;
};

// Writes the capture into options.out_dir atomically (built beside it, then renamed).
SynthSummary RunSynth(const SynthOptions& options, const SynthSubject& subject);

struct TimeSpan {
  double start_s = 0, seconds = 0;
  bool Contains(double t) const { return t >= start_s && t < start_s + seconds; }
};

// A phone walking around the subject while filming: the arc at a steady pace (stopping where
// asked), the height and distance wandering, the hand shaking (hard in `shaken` stretches),
// motion blur from the camera's motion over the exposure, auto exposure and white balance
// drifting, focus breathing, sensor noise, then H.264 at a phone's bitrate.
struct VideoSynthOptions {
  std::string path;  // the MP4 written
  double seconds = 20;
  double fps = 30;
  double shutter = 0.5;      // exposure, as a fraction of the frame interval (1/60 s at 30 fps)
  double bitrate_mbps = 12;  // phones: 12-17 Mbit/s at 1080p
  // Stored turned with rotation metadata (90: a portrait phone video; the frames rendered
  // are width x height upright).
  int rotation_deg = 0;
  double shake_deg = 0.15;       // hand-held shake, amplitude
  std::vector<TimeSpan> shaken;  // stretches of strong shake: smeared frames
  double shaken_deg = 3;         // circles of this radius, 4 per second (75 degrees/s)
  std::vector<TimeSpan> stops;   // stretches where the camera stands still
  double shape_update_s = 0.5;   // how often breathing and expression change the mesh
  void Check() const;
  nlohmann::json ToJson() const;
};

// The video at video.path; the truth in options.out_dir (sparse/: every frame's camera,
// named as the frames stage names keyframes; truth/: mesh, truth.json with per-frame times,
// azimuths and blur). options.views is ignored.
SynthSummary RunSynthVideo(const SynthOptions& options, const VideoSynthOptions& video,
                           const SynthSubject& subject);

}  // namespace facemvs
