// Multi-view texture: per-face view selection with Embree visibility, colour levelling
// across views, blending weighted by viewing angle, resolution and distance to the mask's
// border, baked into the atlas of atlas.h with padded charts.
#pragma once

#include <opencv2/core/mat.hpp>
#include <string>
#include <vector>

#include "facemvs/core/camera.h"
#include "facemvs/core/mesh.h"
#include "facemvs/core/rigid.h"
#include "facemvs/texture/atlas.h"

namespace facemvs {

struct TextureView {
  std::string name;
  Camera camera;
  Rigid3d cam_from_world;
  cv::Mat image;  // CV_32FC3 BGR in [0, 1] or CV_8UC3, the camera's size
  cv::Mat mask;   // CV_8U, 255 on the face; empty: the whole image
};

struct TextureOptions {
  AtlasOptions atlas;
  // Texel density relative to the photos' median resolution on the surface (1: one texel
  // per photo pixel of the best view).
  double resolution_factor = 2.0;
  // Views blended per face: the best by angle, resolution and distance to the mask border.
  // Real photos differ by more than exposure (light that changes with the viewpoint: 5 %
  // median between two Buddha photos after levelling); more views average it out (held-out
  // PSNR on the Buddha, covered pixels, 24.2 dB with 3, 25.6 with 8; the demo 36.8 and 37.2).
  int views_per_face = 8;
  // Views seeing a face at more than acos(min_cos) from its normal are not used.
  double min_cos = 0.2;
  // Within this distance of a mask or image border, in pixels, a view's weight fades to 0.
  double border_pixels = 20;
  // Per-view, per-channel gains that make overlapping views agree (exposure differences).
  bool level_colors = true;
  // With the gains, one vignetting falloff for all views (levelled colours are divided by it).
  bool vignetting = true;
  // Texels around each chart filled from its border (against bleeding at coarse mip levels).
  int padding = 8;
  void Check() const;
};

struct TextureSummary {
  int views = 0;
  int charts = 0;
  int conformal_charts = 0;
  int64_t flipped_faces = 0;
  int atlas_size = 0;
  double texels_per_metre = 0;
  double coverage = 0;          // atlas fraction inside charts
  double unseen_fraction = 0;   // chart texels no view saw (filled from neighbours)
  double faces_unseen_fraction = 0;  // faces whose centre no view sees
  double gain_min = 1, gain_max = 1;  // colour levelling
  // The vignetting model's correction extrapolated to the image corners (1: none), first
  // channel; fitted where the subject is, usually the middle of the frame.
  double vignetting_corner = 1;
  double level_residual = 0;  // median |log ratio| between views after levelling
  double seconds_atlas = 0;  // of `seconds`: segmentation, flattening, packing
  double seconds = 0;
};

// Returns `mesh` with texcoords, face_texcoords and texture set.
TriangleMesh TextureMesh(const TriangleMesh& mesh, const std::vector<TextureView>& views,
                         const TextureOptions& options, TextureSummary* summary = nullptr);

struct TextureStageOptions {
  std::string workspace;
  std::string mesh_path;  // default WS/mesh/mesh.ply
  std::string out_dir;    // default WS/texture
  // Also texture WS/fit/face_3dmm.obj when a fit exists (its own atlas).
  bool texture_3dmm = true;
  // The photos are used at up to this longer side (0: as taken).
  int max_image_size = 3200;
  TextureOptions texture;
  void Check() const;
};

// Writes face.obj, face.mtl, face.png, face.glb and texture.json (and face_3dmm.*).
TextureSummary RunTextureStage(const TextureStageOptions& options);

}  // namespace facemvs
