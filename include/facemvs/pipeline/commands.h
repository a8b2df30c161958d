// The testable bodies of the command-line commands: apps/facemvs only parses options into
// these structs and calls RunX().
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "facemvs/eval/geometry_metrics.h"
#include "facemvs/render/renderer.h"
#include "facemvs/sfm/triangulate.h"

namespace facemvs {

struct RenderCommandOptions {
  std::string mesh_path;
  std::string workspace;        // renders into the cameras of WORKSPACE/sparse
  std::string sparse_dir;       // overrides WORKSPACE/sparse
  std::string out_dir;          // NAME.png, masks/NAME.png, depth_maps/NAME.geometric.bin
  RendererType renderer = RendererType::kEmbree;
  RenderOptions render;
  std::vector<std::string> only;  // image names to render; empty: all
  // Each pixel is the mean of supersample x supersample samples over its area, as a camera's
  // pixel integrates the light falling on it; 1: one sample at the pixel centre. Point samples
  // make a staircase of the silhouette whose half-covered pixels count as wholly covered or
  // wholly missed against a photo's mixed ones: on the Buddha's held-out views 2 x 2 gave
  // 24.84 -> 25.21 dB (3 x 3: 25.25) with the same pixels covered. synth's photos integrate
  // their pixels the same way (SynthOptions::supersample). masks/ marks the pixels at least
  // half covered; depth_maps/ holds the nearest hit of each such pixel.
  int supersample = 2;
  void Check() const;
};
// Returns the number of views rendered.
int RunRender(const RenderCommandOptions& options);

struct EvalCommandOptions {
  std::string workspace;
  // Image measures: photos vs renders (same file names); masks restrict the pixels.
  std::string photos_dir, renders_dir, masks_dir;
  std::vector<std::string> holdout;  // image names; empty: every render present
  // Renders take the held-out photo's exposure (a gain per channel) before they are measured.
  bool match_exposure = true;
  // Geometry measures.
  std::string reference_mesh, target;
  std::string cameras_dir;           // the cameras defining the face region
  std::string align = "none";        // none | cameras | cameras+icp
  std::string estimated_cameras_dir;  // with --align cameras: the model the target lives in
  GeometryEvalOptions geometry;
  std::string out_json, out_html;
  // Reference samples the target misses (farther than the recall threshold), as a PLY cloud.
  std::string missed_ply;
  void Check() const;
};
// Returns the report (also written to out_json / out_html).
nlohmann::json RunEval(const EvalCommandOptions& options);

struct ImportOptions {
  std::string workspace;
  std::string colmap_dir;       // a COLMAP model, text or binary
  std::string transforms_path;  // or a nerfstudio transforms.json
  std::string images_dir;       // optional: photos copied into WORKSPACE/images
  // Sparse points from the photos with the known cameras: auto (when the model has none and
  // every photo is there), always, never.
  std::string triangulate = "auto";
  KnownPoseTriangulationOptions triangulation;
  // Views whose poses contradict their photos: left out with a warning, or (fixed rig
  // cameras, where it means a camera moved) an error naming them.
  bool inconsistent_is_error = false;
  // Views of the model with no photo in images_dir: kept (render and eval need only the
  // cameras), or left out with a warning (a run reconstructs from the photos it was given).
  bool drop_views_without_photos = false;
  // Photos with a longer side above this are copied resized, their cameras and 2D points
  // scaled alike, as sfm does (0 keeps them as they are): a run scores and remembers the
  // same sizes whichever way its cameras come.
  int max_image_size = 0;
  void Check() const;
};
// Writes WORKSPACE/sparse (text); returns the number of images.
int RunImport(const ImportOptions& options);

struct ExportOptions {
  std::string workspace;
  std::string colmap_dir;       // writes a COLMAP model here
  bool binary = false;          // .bin instead of .txt
  std::string transforms_path;  // or a transforms.json (file_path "images/NAME")
  void Check() const;
};
int RunExport(const ExportOptions& options);

struct DemoOptions {
  std::string out_dir = "facemvs-demo";
  int views = 24;
  int width = 800, height = 600;
  // The subject: an identity of this 3DMM (empty: $FACEMVS_MODEL, else the shipped model),
  // fitted back in the fit stage; "none": the procedural head, no fit.
  std::string model_path;
  void Check() const;
};
// Returns the report path.
std::string RunDemo(const DemoOptions& options);

}  // namespace facemvs
