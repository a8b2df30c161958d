// facemvs command line: parses options into each stage's options struct and calls its
// RunX(). Exit status: 0 success, 1 bad input or failure (one sentence on stderr), 2 usage
// error.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <glog/logging.h>
#include <opencv2/core/utility.hpp>
#include <string>
#include <vector>

#include "facemvs/calib/calibration.h"
#include "facemvs/core/camera_json.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/interrupt.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/run_record.h"
#include "facemvs/face/face_stage.h"
#include "facemvs/mesh/reconstruct.h"
#include "facemvs/morph/fit_stage.h"
#include "facemvs/morph/morphable_model.h"
#include "facemvs/mvs/depth_stage.h"
#include "facemvs/mvs/fusion.h"
#include "facemvs/pipeline/batch.h"
#include "facemvs/pipeline/commands.h"
#include "facemvs/pipeline/run.h"
#include "facemvs/pipeline/versions.h"
#include "facemvs/sfm/sfm.h"
#include "facemvs/synth/synth.h"
#include "facemvs/texture/texture.h"
#include "facemvs/version.h"
#include "facemvs/video/keyframes.h"

namespace facemvs {
namespace {

void ParseSize(const std::string& text, int* width, int* height) {
  const auto x = text.find('x');
  try {
    if (x == std::string::npos) throw std::invalid_argument("no x");
    size_t used_w = 0, used_h = 0;
    *width = std::stoi(text.substr(0, x), &used_w);
    *height = std::stoi(text.substr(x + 1), &used_h);
    if (used_w != x || used_h != text.size() - x - 1) throw std::invalid_argument("extra");
  } catch (const std::exception&) {
    ThrowError("--size '", text, "' is not of the form WIDTHxHEIGHT (e.g. 800x600).");
  }
  if (*width <= 0 || *height <= 0) {
    ThrowError("--size ", text, " must have a positive width and height.");
  }
}

Eigen::Vector3d ParseVector(const std::string& text, const char* what) {
  Eigen::Vector3d v;
  char c1 = 0, c2 = 0;
  std::istringstream s(text);
  if (!(s >> v.x() >> c1 >> v.y() >> c2 >> v.z()) || c1 != ',' || c2 != ',') {
    ThrowError(what, " '", text, "' is not of the form X,Y,Z.");
  }
  return v;
}

void Record(const std::string& dir, const nlohmann::json& options, const StageTimer& timer) {
  if (dir.empty() || !DirExists(dir)) return;
  AppendRunRecord(dir, BuildVersions(), options, timer.Stop());
}

std::string ModelHelp(const std::string& what) {
  const std::string shipped = ShippedModelPath();
  return what + " (default: $FACEMVS_MODEL, else the shipped " +
         (shipped.empty() ? std::string("model, not found") : shipped) + "; none: no model)";
}

// --model FILE and --no-model; the stage resolves the default (ResolveModelPath).
void AddModelOptions(CLI::App* cmd, std::string* model_path, const std::string& what) {
  auto* model = cmd->add_option("--model", *model_path, ModelHelp(what));
  cmd->add_flag_callback(
         "--no-model", [model_path]() { *model_path = "none"; }, "Run without a face model")
      ->excludes(model);
}

// The face-aware recovery's expression change between shots (sfm and run).
void AddExpressionOptions(CLI::App* cmd, double* change, double* min_gain) {
  cmd->add_option("--expression-change", *change,
                  "Face-aware recovery: 1-sigma change of the model's expression between shots "
                  "(standardised), given to each shot in a final adjustment (0: a rigid face)")
      ->capture_default_str();
  cmd->add_option("--min-expression-gain", *min_gain,
                  "Keep the shots' expression changes only if they lower the adjustment's cost by "
                  "this share (0 to 1)")
      ->capture_default_str();
}

void AddLightingOptions(CLI::App* cmd, RenderOptions* render, std::string* light) {
  cmd->add_option("--ambient", render->ambient, "Ambient light term")->capture_default_str();
  cmd->add_option("--diffuse", render->diffuse, "Lambertian light term")->capture_default_str();
  cmd->add_option("--light", *light, "Direction towards the light in world coordinates, X,Y,Z")
      ->capture_default_str();
}

void AddSynth(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "synth", "Render a synthetic capture with ground truth (cameras, depth, masks, chessboards)");
  auto o = std::make_shared<SynthOptions>();
  auto mesh = std::make_shared<std::string>();
  auto model = std::make_shared<ModelSubjectOptions>();
  auto size = std::make_shared<std::string>("800x600");
  auto background = std::make_shared<std::string>("plain");
  auto expressions = std::make_shared<std::vector<std::string>>();
  auto builtin = std::make_shared<bool>(false);
  auto light = std::make_shared<std::string>("0.4,0.6,1");
  cmd->add_option("--mesh", *mesh, "Subject mesh: OBJ with texture, or OBJ/PLY with vertex colours "
                                   "(metres, +Y up, face towards +Z)");
  cmd->add_option("--model", model->model_path, "3DMM HDF5 file: a random identity as subject");
  cmd->add_option("--identity-seed", model->identity_seed, "Seed of the 3DMM identity")
      ->capture_default_str();
  cmd->add_option("--expression", *expressions, "Blendshape NAME=WEIGHT (repeatable)");
  cmd->add_flag("--builtin", *builtin, "Use the built-in procedural head");
  cmd->add_option("--out", o->out_dir, "Output folder (created; replaced if an earlier capture)")
      ->required();
  cmd->add_option("--views", o->views, "Number of views")->capture_default_str();
  cmd->add_option("--rig", o->rig_cameras,
                  "A fixed rig: render from this COLMAP model's cameras (names, poses, one "
                  "shared intrinsics) instead of an arc around the subject");
  cmd->add_option("--arc", o->arc_deg, "Arc around the head, degrees")->capture_default_str();
  cmd->add_option("--elevation-jitter", o->elevation_jitter_deg, "Elevation jitter, +- degrees")
      ->capture_default_str();
  cmd->add_option("--distance", o->distance, "Camera distance to the head centre, metres")
      ->capture_default_str();
  cmd->add_option("--size", *size, "Image size WIDTHxHEIGHT")->capture_default_str();
  cmd->add_option("--hfov", o->hfov_deg, "Horizontal field of view, degrees")->capture_default_str();
  cmd->add_option("--k1", o->k1, "Radial distortion k1")->capture_default_str();
  cmd->add_option("--k2", o->k2, "Radial distortion k2")->capture_default_str();
  cmd->add_option("--noise", o->noise_sigma, "Gaussian pixel noise sigma in [0,1] units")
      ->capture_default_str();
  cmd->add_option("--exposure-jitter", o->exposure_jitter, "Per-view gain in 1 +- jitter")
      ->capture_default_str();
  cmd->add_option("--blur", o->blur_sigma, "Gaussian blur sigma, pixels")->capture_default_str();
  cmd->add_option("--supersample", o->supersample,
                  "Samples per pixel along each side, averaged as a sensor pixel integrates "
                  "(1: the pixel centre; the truth is sampled at the centres either way)")
      ->capture_default_str();
  cmd->add_option("--background", *background, "plain or clutter")->capture_default_str();
  cmd->add_option("--seed", o->seed, "Random seed (captures are deterministic per seed)")
      ->capture_default_str();
  cmd->add_option("--calibration-views", o->calibration_views, "Chessboard photos (0: none)")
      ->capture_default_str();
  cmd->add_option("--board-square", o->board_square, "Chessboard square, metres")
      ->capture_default_str();
  AddLightingOptions(cmd, &o->lighting, light.get());
  // Photo realism: each effect alone, or --realistic for a plausible mix (explicit options
  // override its values).
  PhotoRealism& pr = o->realism;
  auto realistic = std::make_shared<bool>(false);
  auto jpeg = std::make_shared<std::string>("");
  cmd->add_flag("--realistic", *realistic,
                "A phone in a room: every effect below, exposure jitter 0.12, read noise 0.004, "
                "a cluttered background");
  cmd->add_option("--specular", pr.specular, "Specular lobe strength (skin sheen; --realistic 0.3)")
      ->capture_default_str();
  cmd->add_option("--roughness", pr.roughness, "Specular roughness (0-1)")->capture_default_str();
  cmd->add_option("--roughness-variation", pr.roughness_variation,
                  "Roughness map: +- this fraction over the surface")
      ->capture_default_str();
  cmd->add_option("--subsurface", pr.subsurface, "Wrap-lighting width for a subsurface look "
                                                 "(--realistic 0.4)")
      ->capture_default_str();
  cmd->add_flag("--environment", pr.environment,
                "A room's light (key with shadows, fill, ceiling, window, sky)");
  cmd->add_option("--white-balance-jitter", pr.white_balance_jitter,
                  "Per-photo channel gains in 1 +- jitter (--realistic 0.04)")
      ->capture_default_str();
  cmd->add_option("--vignetting", pr.vignetting, "Brightness lost at the corners (--realistic 0.3)")
      ->capture_default_str();
  cmd->add_option("--defocus", pr.defocus_max_px,
                  "Per-photo defocus blur sigma up to this, px (--realistic 1)")
      ->capture_default_str();
  cmd->add_option("--shot-noise", pr.shot_noise,
                  "Signal-dependent noise variance per unit signal (--realistic 0.0004)")
      ->capture_default_str();
  cmd->add_option("--jpeg", *jpeg, "JPEG quality range MIN-MAX per photo, e.g. 85-92 (default PNG)");
  cmd->add_option("--motion", pr.motion_px,
                  "Subject moves up to this many px between shots (--realistic 2)")
      ->capture_default_str();
  cmd->add_option("--expression-jitter", pr.expression_jitter,
                  "Blinks and breathing between shots: blendshape weight, or mm for meshes "
                  "(--realistic 0.25)")
      ->capture_default_str();
  cmd->add_flag("--exif-focal,!--no-exif-focal", pr.exif_focal,
                "JPEGs record the focal length in Exif as a phone does: 35 mm equivalent in "
                "whole mm (--realistic: on)");
  // A walk-around video instead of photos.
  auto video = std::make_shared<VideoSynthOptions>();
  auto shaken = std::make_shared<std::vector<std::string>>();
  auto stops = std::make_shared<std::vector<std::string>>();
  cmd->add_option("--video", video->path,
                  "Render a walk-around video (H.264 MP4) to this file instead of photos; the "
                  "truth (every frame's camera, the mesh) goes to --out");
  cmd->add_option("--video-seconds", video->seconds, "Video length, s")->capture_default_str();
  cmd->add_option("--fps", video->fps, "Video frame rate")->capture_default_str();
  cmd->add_option("--shutter", video->shutter,
                  "Exposure as a fraction of the frame interval (motion blur)")
      ->capture_default_str();
  cmd->add_option("--bitrate", video->bitrate_mbps, "H.264 bitrate, Mbit/s")->capture_default_str();
  cmd->add_option("--video-rotation", video->rotation_deg,
                  "Store frames turned with this rotation metadata (90: a portrait phone video)")
      ->capture_default_str();
  cmd->add_option("--shake", video->shake_deg, "Hand shake amplitude, degrees")
      ->capture_default_str();
  cmd->add_option("--shaken", *shaken,
                  "START:SECONDS of strong shake (smeared frames; repeatable)");
  cmd->add_option("--stop", *stops, "START:SECONDS where the camera stands still (repeatable)");
  cmd->callback([=]() {
    StageTimer timer("synth");
    const auto spans = [](const std::vector<std::string>& in, const char* flag) {
      std::vector<TimeSpan> out;
      for (const std::string& s : in) {
        const auto colon = s.find(':');
        TimeSpan span;
        try {
          if (colon == std::string::npos) throw std::invalid_argument("no :");
          span.start_s = std::stod(s.substr(0, colon));
          span.seconds = std::stod(s.substr(colon + 1));
        } catch (const std::exception&) {
          ThrowError(flag, " '", s, "' is not of the form START:SECONDS, e.g. 8:2.");
        }
        out.push_back(span);
      }
      return out;
    };
    video->shaken = spans(*shaken, "--shaken");
    video->stops = spans(*stops, "--stop");
    if (*realistic) {
      SynthOptions mix = *o;
      mix.MakeRealistic();
      const auto take = [&](const char* flag, auto member) {
        if (cmd->count(flag) == 0) (*o).*member = mix.*member;
      };
      const auto take_realism = [&](const char* flag, auto member) {
        if (cmd->count(flag) == 0) o->realism.*member = mix.realism.*member;
      };
      take("--exposure-jitter", &SynthOptions::exposure_jitter);
      take("--noise", &SynthOptions::noise_sigma);
      if (cmd->count("--background") == 0) *background = "clutter";
      take_realism("--specular", &PhotoRealism::specular);
      take_realism("--subsurface", &PhotoRealism::subsurface);
      take_realism("--environment", &PhotoRealism::environment);
      take_realism("--white-balance-jitter", &PhotoRealism::white_balance_jitter);
      take_realism("--vignetting", &PhotoRealism::vignetting);
      take_realism("--defocus", &PhotoRealism::defocus_max_px);
      take_realism("--shot-noise", &PhotoRealism::shot_noise);
      take_realism("--jpeg", &PhotoRealism::jpeg_quality_min);
      take_realism("--jpeg", &PhotoRealism::jpeg_quality_max);
      take_realism("--motion", &PhotoRealism::motion_px);
      take_realism("--expression-jitter", &PhotoRealism::expression_jitter);
      take_realism("--exif-focal", &PhotoRealism::exif_focal);
    }
    if (!jpeg->empty()) {
      const auto dash = jpeg->find('-');
      try {
        o->realism.jpeg_quality_min = std::stoi(jpeg->substr(0, dash));
        o->realism.jpeg_quality_max = dash == std::string::npos
                                          ? o->realism.jpeg_quality_min
                                          : std::stoi(jpeg->substr(dash + 1));
      } catch (const std::exception&) {
        ThrowError("--jpeg must be a quality or a range MIN-MAX, e.g. 85-92 (got '", *jpeg, "').");
      }
    }
    ParseSize(*size, &o->width, &o->height);
    o->lighting.light_direction_in_world = ParseVector(*light, "--light");
    if (*background == "plain") {
      o->background = SynthBackground::kPlain;
    } else if (*background == "clutter") {
      o->background = SynthBackground::kClutter;
    } else {
      ThrowError("--background must be plain or clutter (got '", *background, "').");
    }
    const int sources = !mesh->empty() + !model->model_path.empty() + *builtin;
    if (sources != 1) ThrowError("synth needs exactly one of --mesh, --model or --builtin.");
    o->Check();
    SynthSubject subject;
    if (!mesh->empty()) {
      subject = LoadMeshSubject(*mesh);
    } else if (*builtin) {
      subject = MakeBuiltinSubject();
    } else {
      for (const std::string& e : *expressions) {
        const auto eq = e.find('=');
        float w = 0;
        try {
          if (eq == std::string::npos) throw std::invalid_argument("no =");
          w = std::stof(e.substr(eq + 1));
        } catch (const std::exception&) {
          ThrowError("--expression '", e, "' is not of the form NAME=WEIGHT.");
        }
        model->expressions.emplace_back(e.substr(0, eq), w);
      }
      subject = MakeModelSubject(*model);
    }
    if (!video->path.empty()) {
      if (!o->rig_cameras.empty()) ThrowError("synth: --rig renders photos, not a --video.");
      const SynthSummary summary = RunSynthVideo(*o, *video, subject);
      nlohmann::json options = o->ToJson();
      options["subject"] = subject.description;
      options["video"] = video->ToJson();
      Record(o->out_dir, options, timer);
      std::printf("synth: a %d-frame video in %.1f s -> %s (truth in %s)\n", summary.views,
                  summary.seconds, video->path.c_str(), o->out_dir.c_str());
      return;
    }
    const SynthSummary summary = RunSynth(*o, subject);
    nlohmann::json options = o->ToJson();
    options["subject"] = subject.description;
    Record(o->out_dir, options, timer);
    std::printf("synth: %d views and %d chessboard photos in %.1f s -> %s\n", summary.views,
                summary.calibration_views, summary.seconds, o->out_dir.c_str());
  });
}

void AddRender(CLI::App& app) {
  auto* cmd = app.add_subcommand("render", "Render a mesh into the cameras of a workspace");
  auto o = std::make_shared<RenderCommandOptions>();
  auto renderer = std::make_shared<std::string>("embree");
  auto light = std::make_shared<std::string>("0.4,0.6,1");
  cmd->add_option("--mesh", o->mesh_path, "Mesh to render (OBJ or PLY)")->required();
  cmd->add_option("--workspace", o->workspace, "Workspace whose sparse/ cameras are used");
  cmd->add_option("--sparse", o->sparse_dir, "A COLMAP text model instead of WORKSPACE/sparse");
  cmd->add_option("--renderer", *renderer, "embree or osmesa")->capture_default_str();
  cmd->add_option("--out", o->out_dir, "Output folder")->required();
  cmd->add_option("--only", o->only, "Render only these image names");
  cmd->add_flag("--unlit", o->render.unlit, "Albedo only (for texture-baked reconstructions)");
  cmd->add_option("--supersample", o->supersample,
                  "Samples per pixel along each side, averaged as a camera pixel integrates "
                  "(1: the pixel centre)")
      ->capture_default_str();
  AddLightingOptions(cmd, &o->render, light.get());
  cmd->callback([=]() {
    StageTimer timer("render");
    o->renderer = RendererTypeFromName(*renderer);
    o->render.light_direction_in_world = ParseVector(*light, "--light");
    const int n = RunRender(*o);
    Record(o->workspace.empty() ? o->out_dir : o->workspace,
           {{"mesh", o->mesh_path}, {"renderer", *renderer}, {"out", o->out_dir},
            {"unlit", o->render.unlit}, {"supersample", o->supersample}},
           timer);
    std::printf("render: %d views with %s -> %s\n", n, renderer->c_str(), o->out_dir.c_str());
  });
}

void AddEval(CLI::App& app) {
  auto* cmd = app.add_subcommand("eval", "Measure renders against photos and a mesh against a reference");
  auto o = std::make_shared<EvalCommandOptions>();
  auto region = std::make_shared<std::string>("face");
  auto holdout = std::make_shared<std::string>();
  cmd->add_option("--workspace", o->workspace, "Workspace (defaults for every path)");
  cmd->add_option("--photos", o->photos_dir, "Folder of photos");
  cmd->add_option("--renders", o->renders_dir, "Folder of renders with the photos' names");
  cmd->add_option("--masks", o->masks_dir, "Folder of 8-bit masks limiting the pixels measured");
  cmd->add_option("--holdout", *holdout, "Comma-separated image names to measure");
  cmd->add_flag("!--no-exposure-match", o->match_exposure,
                "Measure renders as they are, without the photo's exposure (per-channel gain)");
  cmd->add_option("--reference", o->reference_mesh, "Reference mesh (ground truth)");
  cmd->add_option("--target", o->target, "Reconstruction: mesh or point cloud");
  cmd->add_option("--region", *region, "face or all")->capture_default_str();
  cmd->add_option("--cameras", o->cameras_dir, "True cameras (COLMAP text) defining the face region");
  cmd->add_option("--align", o->align,
                  "none, cameras (estimated camera centres onto true ones), or cameras+icp "
                  "(then a similarity ICP of the target onto the reference's face region)")
      ->capture_default_str();
  cmd->add_option("--estimated-cameras", o->estimated_cameras_dir,
                  "Estimated cameras: compared with --cameras, and the frame of --target for "
                  "--align cameras");
  cmd->add_option("--spacing", o->geometry.sample_spacing_m, "Surface sampling, metres")
      ->capture_default_str();
  cmd->add_option("--out", o->out_json, "report.json path (an .html is written beside it)");
  cmd->add_option("--missed", o->missed_ply,
                  "Write the reference samples farther than 1 mm from the target (the holes "
                  "the recall counts) to this PLY");
  cmd->callback([=]() {
    StageTimer timer("eval");
    if (*region == "face") {
      o->geometry.region = EvalRegion::kFace;
    } else if (*region == "all") {
      o->geometry.region = EvalRegion::kAll;
    } else {
      ThrowError("--region must be face or all (got '", *region, "').");
    }
    std::stringstream names(*holdout);
    for (std::string n; std::getline(names, n, ',');) {
      if (!n.empty()) o->holdout.push_back(n);
    }
    const nlohmann::json report = RunEval(*o);
    Record(o->workspace.empty() ? ParentPath(o->out_json) : o->workspace,
           {{"reference", o->reference_mesh}, {"target", o->target}, {"region", *region},
            {"align", o->align}},
           timer);
    std::printf("%s\n", report.dump(2).c_str());
  });
}

void AddCalibrate(CLI::App& app) {
  auto* cmd = app.add_subcommand("calibrate", "Chessboard calibration of the camera (OpenCV)");
  auto o = std::make_shared<CalibrationOptions>();
  auto board = std::make_shared<std::string>("9x6");
  auto model = std::make_shared<std::string>("radial");
  auto out = std::make_shared<std::string>();
  cmd->add_option("--images", o->images_dir, "Folder of chessboard photos")->required();
  cmd->add_option("--board", *board, "Inner corners, COLUMNSxROWS")->capture_default_str();
  cmd->add_option("--square", o->square_m, "Square size, metres")->capture_default_str();
  cmd->add_option("--model", *model, "pinhole, radial (k1 k2) or opencv (k1 k2 p1 p2 k3)")
      ->capture_default_str();
  cmd->add_flag("--fix-aspect", o->fix_aspect, "Hold fx = fy");
  cmd->add_option("--out", *out, "camera.json to write")->required();
  cmd->callback([=]() {
    StageTimer timer("calibrate");
    ParseBoardSize(*board, &o->board_columns, &o->board_rows);
    o->model = CalibrationModelFromName(*model);
    const CalibrationResult r = RunCalibration(*o);
    const std::string parent = ParentPath(*out);
    if (!parent.empty()) EnsureWritableDir(parent);
    WriteFileAtomic(*out, r.ToJson(*o).dump(2) + "\n");
    for (const auto& [name, rms] : r.image_rms_px) {
      const bool rejected =
          std::find(r.rejected.begin(), r.rejected.end(), name) != r.rejected.end();
      std::printf("  %-24s %.3f px%s\n", name.c_str(), rms, rejected ? "  (dropped)" : "");
    }
    for (const auto& name : r.not_found) std::printf("  %-24s no board found\n", name.c_str());
    const Intrinsics k = r.camera.GetIntrinsics();
    std::printf("calibrate: %s %dx%d fx %.2f fy %.2f cx %.2f cy %.2f k1 %.4f k2 %.4f; RMS %.3f px "
                "over %zu images -> %s\n",
                CameraModelName(r.camera.model).c_str(), r.camera.width, r.camera.height, k.fx,
                k.fy, k.cx, k.cy, k.k1, k.k2, r.rms_px, r.used.size(), out->c_str());
    Record(parent.empty() ? "." : parent, {{"images", o->images_dir}, {"board", *board},
                                           {"square_m", o->square_m}, {"model", *model}},
           timer);
  });
}

void AddSfm(CLI::App& app) {
  auto* cmd = app.add_subcommand("sfm", "Structure from motion with COLMAP (CPU)");
  auto o = std::make_shared<SfmOptions>();
  cmd->add_option("--images", o->images_dir, "Folder of photos")->required();
  cmd->add_option("--workspace", o->workspace, "Workspace folder")->required();
  cmd->add_option("--camera", o->camera_json, "camera.json from calibrate (intrinsics fixed)");
  cmd->add_option("--matcher", o->matcher,
                  "exhaustive (every pair), sequential (name order, as video frames), pairs "
                  "(each photo's best partners by a look at small copies), or auto "
                  "(exhaustive up to --exhaustive-max-photos, pairs beyond)")
      ->capture_default_str();
  cmd->add_option("--exhaustive-max-photos", o->exhaustive_max_photos,
                  "With --matcher auto: match every pair up to this many photos")
      ->capture_default_str();
  cmd->add_option("--pair-neighbours", o->pair_selection.neighbours,
                  "With --matcher pairs: partners each photo is matched with")
      ->capture_default_str();
  cmd->add_option("--mask-dir", o->mask_dir, "Masks NAME.png: features only where non-zero");
  cmd->add_option("--max-image-size", o->max_image_size, "Longer image side, pixels")
      ->capture_default_str();
  cmd->add_option("--min-focal-ratio", o->min_focal_ratio,
                  "Shortest plausible focal length over the longer photo side (fisheye: lower)")
      ->capture_default_str();
  cmd->add_option("--max-focal-ratio", o->max_focal_ratio,
                  "Longest plausible focal length over the longer photo side")
      ->capture_default_str();
  cmd->add_option("--max-features", o->max_features,
                  "COLMAP features kept per photo (largest scales first)")
      ->capture_default_str();
  cmd->add_option("--sift-peak-threshold", o->sift_peak_threshold,
                  "SIFT detection threshold (COLMAP's default 0.0067 is too high for skin)")
      ->capture_default_str();
  cmd->add_option("--features", o->features,
                  "COLMAP features: sift, affine (DSP-SIFT with affine shapes and guided "
                  "matching: wide baselines), or auto (SIFT, then affine if photos are left; "
                  "affine at once where the photos stand far apart, --face-first-step)")
      ->capture_default_str();
  cmd->add_option("--two-view-tracks", o->two_view_tracks,
                  "Mapper: points only two photos see are keep, ignore (COLMAP's default), or "
                  "auto (kept with affine features or where the photos stand far apart)")
      ->capture_default_str();
  cmd->add_option("--init-min-inliers", o->init_min_num_inliers,
                  "Mapper: inliers of the initial pair")->capture_default_str();
  cmd->add_option("--init-min-tri-angle", o->init_min_tri_angle_deg,
                  "Mapper: triangulation angle of the initial pair, degrees")->capture_default_str();
  cmd->add_option("--threads", o->num_threads, "Threads (-1: all)")->capture_default_str();
  cmd->add_option("--init", o->init,
                  "auto (COLMAP, then the face when COLMAP registers too few; the face first "
                  "where the photos stand far apart, --face-first-step), colmap, or landmarks "
                  "(face-aware recovery only)")
      ->capture_default_str();
  AddModelOptions(cmd, &o->face.model_path, "3DMM (HDF5) for face-aware camera recovery");
  cmd->add_flag_callback(
      "--keep-all-photos",
      [o]() {
        o->screen.duplicate_max_difference = 0;
        o->screen.blur_min_ratio = 0;
        o->screen.detect_orientation = false;
      },
      "Use every photo as stored: no duplicate, blur or orientation checks");
  cmd->add_flag("--guided-matching", o->face.guided_matching,
                "Face-aware recovery: match again under the recovered epipolar geometry (very "
                "noisy or blurred photos)");
  AddExpressionOptions(cmd, &o->face.expression_change, &o->face.min_expression_gain);
  cmd->add_option("--focal-guess", o->face.focal_guess,
                  "Face-aware recovery without --camera: focal length / longer image side")
      ->capture_default_str();
  cmd->add_option("--face-first-step", o->face_first_min_step_deg,
                  "With --init auto: where the faces put neighbouring photos further apart "
                  "than this (median, degrees), the face-aware recovery runs first and COLMAP "
                  "only if it leaves photos out (0: COLMAP first)")
      ->capture_default_str();
  cmd->add_flag_callback(
      "--no-face-focal", [o]() { o->face_focal_when_wide = false; },
      "Where the photos stand far apart, let COLMAP refine the focal length instead of "
      "holding the face-aware recovery's");
  cmd->add_flag_callback(
      "--no-exif-focal", [o]() { o->use_exif_focal = false; },
      "Ignore the focal length the photos' Exif records (COLMAP guesses; the face-aware "
      "recovery starts from --focal-guess)");
  cmd->add_option("--landmark-init-max-yaw", o->face.landmark_init_max_yaw_deg,
                  "Face-aware recovery: views turned further (by their landmarks) start from "
                  "their features, from their landmarks only if those cannot place them, degrees")
      ->capture_default_str();
  cmd->callback([=]() {
    o->face.model_path = ResolveModelPath(o->face.model_path);
    StageTimer timer("sfm");
    const SfmSummary s = RunSfm(*o);
    Record(o->workspace,
           {{"images", o->images_dir},
            {"camera", o->camera_json},
            {"matcher", o->matcher},
            {"exhaustive_max_photos", o->exhaustive_max_photos},
            {"pair_neighbours", o->pair_selection.neighbours},
            {"matcher_used", s.matcher},
            {"pairs_matched", s.pairs_matched},
            {"mask_dir", o->mask_dir},
            {"max_image_size", o->max_image_size},
            {"min_focal_ratio", o->min_focal_ratio},
            {"max_focal_ratio", o->max_focal_ratio},
            {"sift_peak_threshold", o->sift_peak_threshold},
            {"max_features", o->max_features},
            {"init_min_inliers", o->init_min_num_inliers},
            {"init_min_tri_angle", o->init_min_tri_angle_deg},
            {"init", o->init},
            {"model", o->face.model_path},
            {"method", s.method},
            {"colmap_registered", s.colmap_registered},
            {"exif_focal_35mm", s.exif_focal_35mm},
            {"face_step_deg", s.face_step_deg},
            {"two_view_tracks", o->two_view_tracks},
            {"two_view_tracks_kept", s.two_view_tracks},
            {"face_focal_when_wide", o->face_focal_when_wide},
            {"focal_from_face", s.focal_from_face},
            {"expression_change", o->face.expression_change},
            {"min_expression_gain", o->face.min_expression_gain},
            {"face_expression_gain", s.face.expression_gain},
            {"face_expression_kept", s.face.expression_kept},
            {"colmap_skipped", s.colmap_skipped},
            {"exif_focal", s.exif_note},
            {"pose_source", s.source},
            {"registered", s.registered},
            {"duplicates", s.duplicates},
            {"images_total", s.images}},
           timer);
    const std::string copies =
        s.duplicates.empty()
            ? std::string()
            : StrCat(" and ", s.duplicates.size(), " taken twice with their twins' cameras");
    std::printf(
        "sfm: %d of %d images registered (%s)%s, %d points, mean reprojection error "
        "%.3f px, mean track length %.2f, %.1f s -> %s/sparse\n",
        s.registered, s.images,
        s.method == "colmap"
            ? "COLMAP"
            : StrCat("face-aware: ", s.face.from_landmarks.size(), " from landmarks, ",
                     s.face.from_features.size(), " from features; COLMAP ", s.colmap_registered)
                  .c_str(),
        copies.c_str(), s.points, s.mean_reprojection_error_px, s.mean_track_length, s.seconds,
        o->workspace.c_str());
  });
}

void AddImport(CLI::App& app) {
  auto* cmd = app.add_subcommand("import", "Import known cameras (COLMAP model, transforms.json)");
  auto o = std::make_shared<ImportOptions>();
  cmd->add_option("--workspace", o->workspace, "Workspace to write sparse/ into")->required();
  cmd->add_option("--colmap", o->colmap_dir, "A COLMAP model folder (text or binary)");
  cmd->add_option("--transforms", o->transforms_path, "A nerfstudio transforms.json");
  cmd->add_option("--images", o->images_dir, "Folder of the photos (copied into the workspace)");
  cmd->add_option("--triangulate", o->triangulate,
                  "Sparse points from the photos with the known cameras: auto (when the model "
                  "has none), always or never")
      ->capture_default_str();
  cmd->add_option("--max-image-size", o->max_image_size,
                  "Longer side of the copied photos, px (larger ones are resized with their "
                  "cameras; 0 keeps them as they are)")
      ->capture_default_str();
  cmd->callback([=]() {
    StageTimer timer("import");
    const int n = RunImport(*o);
    Record(o->workspace,
           {{"colmap", o->colmap_dir},
            {"transforms", o->transforms_path},
            {"max_image_size", o->max_image_size}},
           timer);
    std::printf("import: %d images -> %s/sparse\n", n, o->workspace.c_str());
  });
}

void AddExport(CLI::App& app) {
  auto* cmd = app.add_subcommand("export", "Export cameras (COLMAP model, transforms.json)");
  auto o = std::make_shared<ExportOptions>();
  cmd->add_option("--workspace", o->workspace,
                  "Workspace whose cameras are exported (sparse/, with any views a run held out)")
      ->required();
  cmd->add_option("--colmap", o->colmap_dir, "Write a COLMAP model into this folder");
  cmd->add_flag("--binary", o->binary, "COLMAP binary format instead of text");
  cmd->add_option("--transforms", o->transforms_path,
                  "Write a nerfstudio transforms.json (frames point to images/NAME)");
  cmd->callback([=]() {
    StageTimer timer("export");
    const int n = RunExport(*o);
    Record(o->workspace, {{"colmap", o->colmap_dir}, {"transforms", o->transforms_path}}, timer);
    std::printf("export: %d images\n", n);
  });
}

void AddLandmarks(CLI::App& app) {
  auto* cmd = app.add_subcommand("landmarks", "68 face landmarks per view (dlib) and in 3D");
  auto o = std::make_shared<LandmarksStageOptions>();
  cmd->add_option("--workspace", o->workspace, "Workspace with images/ and sparse/")->required();
  cmd->add_option("--predictor", o->detector.predictor_path, "dlib 68-point shape predictor")
      ->capture_default_str();
  cmd->add_option("--inlier-px", o->triangulation.inlier_px, "Triangulation inlier threshold, px")
      ->capture_default_str();
  cmd->add_option("--max-yaw", o->triangulation.max_yaw_deg,
                  "Views beyond this angle from the face are not used for triangulation, degrees")
      ->capture_default_str();
  cmd->add_option("--box-jitter", o->detector.box_jitter,
                  "Shape predictor averaged over boxes shifted by this fraction (0: one fit)")
      ->capture_default_str();
  cmd->add_flag("!--no-mirror", o->detector.mirror,
                "Do not average the shape predictor with its fit on the mirrored photo");
  cmd->callback([=]() {
    StageTimer timer("landmarks");
    const LandmarksSummary s = RunLandmarksStage(*o);
    Record(o->workspace,
           {{"predictor", o->detector.predictor_path},
            {"inlier_px", o->triangulation.inlier_px},
            {"max_yaw_deg", o->triangulation.max_yaw_deg},
            {"box_jitter", o->detector.box_jitter},
            {"mirror", o->detector.mirror},
            {"detected", s.detected.size()},
            {"no_face", s.no_face}},
           timer);
    std::printf("landmarks: a face in %zu of %d views; %d landmarks triangulated, reprojection "
                "RMS %.2f px -> %s/landmarks3d.txt\n",
                s.detected.size(), s.images, s.landmarks3d, s.rms_px, o->workspace.c_str());
  });
}

void AddMask(CLI::App& app) {
  auto* cmd = app.add_subcommand("mask", "Face masks per view (skin GMM x landmark hull)");
  auto o = std::make_shared<MaskStageOptions>();
  cmd->add_option("--workspace", o->workspace, "Workspace with images/, sparse/, landmarks/")
      ->required();
  cmd->add_option("--skin-threshold", o->mask.skin_threshold, "Skin posterior threshold")
      ->capture_default_str();
  cmd->add_option("--forehead", o->mask.forehead_fraction,
                  "Forehead above the brows, fraction of the nose-bridge-to-chin distance")
      ->capture_default_str();
  cmd->add_option("--cheek-depth", o->cheek_depth,
                  "Cheeks behind the jaw-line landmarks, fraction of the face width")
      ->capture_default_str();
  AddModelOptions(cmd, &o->model_path,
                  "3DMM (HDF5) fitted to the 3D landmarks; its face region is the mask "
                  "(--no-model: the landmark hull)");
  cmd->add_option("--region", o->model_region, "Face region of the model")->capture_default_str();
  cmd->add_option("--model-forehead", o->model_forehead,
                  "The model's forehead above the region, up to this fraction of the "
                  "nasion-to-chin distance (0: the region alone)")
      ->capture_default_str();
  cmd->callback([=]() {
    o->model_path = ResolveModelPath(o->model_path);
    StageTimer timer("mask");
    const MaskSummary s = RunMaskStage(*o);
    Record(o->workspace,
           {{"skin_threshold", o->mask.skin_threshold},
            {"forehead_fraction", o->mask.forehead_fraction},
            {"cheek_depth", o->cheek_depth},
            {"model", o->model_path},
            {"from_model", s.from_model},
            {"model_landmark_rms_mm", s.model_landmark_rms_mm}},
           timer);
    std::printf("mask: %d face masks (%s) -> %s/masks\n", s.written,
                s.from_model ? "the model's face region" : "landmark hull", o->workspace.c_str());
  });
}

void AddDepth(CLI::App& app) {
  auto* cmd = app.add_subcommand("depth", "Depth and normal maps on every view (CPU)");
  auto o = std::make_shared<DepthStageOptions>();
  auto bench = std::make_shared<bool>(false);
  // Options shared by both methods: unset (-1) keeps the chosen method's default.
  auto views = std::make_shared<int>(-1), best_k = std::make_shared<int>(-1);
  auto max_cost = std::make_shared<double>(-1);
  PatchMatchOptions& pm = o->patch_match;
  cmd->add_option("--workspace", o->workspace, "Workspace with images/ and sparse/")->required();
  cmd->add_option("--method", o->method, "patchmatch or sweep (fronto-parallel plane sweep)")
      ->capture_default_str();
  cmd->add_option("--max-image-size", o->max_image_size, "Longer image side for stereo, px")
      ->capture_default_str();
  cmd->add_option("--views", *views, "Source views per reference view (default: patchmatch " +
                                         std::to_string(pm.num_sources) + ", sweep " +
                                         std::to_string(o->sweep.num_sources) + ")");
  cmd->add_option("--best-k", *best_k, "Costs averaged over the best k sources (default: " +
                                           std::to_string(pm.best_k) + ", sweep " +
                                           std::to_string(o->sweep.best_k) + ")");
  cmd->add_option("--max-cost", *max_cost, "Largest aggregated 1 - NCC accepted (default: " +
                                               StrCat(pm.max_cost) + ", sweep " +
                                               StrCat(o->sweep.max_cost) + ")");
  cmd->add_option("--window-radius", pm.window_radius, "patchmatch: patch half side, px")
      ->capture_default_str();
  cmd->add_option("--window-step", pm.window_step, "patchmatch: sample every step-th pixel")
      ->capture_default_str();
  cmd->add_option("--sigma-color", pm.sigma_color, "patchmatch: bilateral intensity sigma (0-1)")
      ->capture_default_str();
  cmd->add_option("--levels", pm.levels, "patchmatch: pyramid levels, coarse to fine")
      ->capture_default_str();
  cmd->add_option("--iterations", pm.coarse_iterations, "patchmatch: sweeps at the coarsest level")
      ->capture_default_str();
  cmd->add_option("--fine-iterations", pm.fine_iterations, "patchmatch: sweeps at finer levels")
      ->capture_default_str();
  cmd->add_option("--resumed-iterations", pm.resumed_iterations,
                  "patchmatch: sweeps at the first level above the alignment pass's result")
      ->capture_default_str();
  cmd->add_option("--far-directions", pm.fine_far_directions,
                  "patchmatch: far candidates per sweep above the coarsest level (0, 2 or 4)")
      ->capture_default_str();
  cmd->add_option("--geometric-iterations", pm.geometric_iterations,
                  "patchmatch: sweeps of the geometric-consistency pass (0: off)")
      ->capture_default_str();
  cmd->add_option("--geometric-far-directions", pm.geometric_far_directions,
                  "patchmatch: far candidates per sweep of the geometric pass (0, 2 or 4)")
      ->capture_default_str();
  cmd->add_flag("!--geometric-total-cost", pm.geometric_photometric_limit,
                "patchmatch: the geometric pass rejects by the whole cost, geometric part "
                "included (by default the photometric part alone)");
  cmd->add_option("--max-angle", pm.max_angle_deg, "patchmatch: largest triangulation angle, deg")
      ->capture_default_str();
  cmd->add_option("--planes", o->sweep.num_planes, "sweep: depth planes")->capture_default_str();
  cmd->add_option("--window", o->sweep.window, "sweep: ZNCC window side, px (odd)")
      ->capture_default_str();
  cmd->add_option("--min-consistent", o->consistency.min_consistent,
                  "Source depth maps that must confirm a depth")
      ->capture_default_str();
  cmd->add_option("--consistent-px", o->consistency.max_reprojection_px,
                  "Forward-backward reprojection error a confirming source may leave, px")
      ->capture_default_str();
  cmd->add_flag("!--strict-consistency", o->consistency.fewer_for_few_sources,
                "Ask --min-consistent confirmations of every view, also of views with 3 or fewer "
                "sources (by default they ask 1)");
  cmd->add_flag("!--no-masks", o->use_masks, "Ignore WS/masks");
  cmd->add_flag("!--no-refine-poses", o->refine_poses,
                "patchmatch: keep the aligned poses (no photometric refinement on the quick "
                "pass's surface)");
  cmd->add_flag("--refine-focal", o->refinement.refine_focal,
                "patchmatch: refine each camera's focal length in that refinement too (for "
                "recovered cameras; experimental, see README)");
  cmd->add_flag("!--no-align", o->align_views,
                "patchmatch: keep the cameras' poses (no alignment of the views to each other)");
  cmd->add_option("--align-size", o->align_max_size,
                  "patchmatch: longer image side of the quick pass the views are aligned on, px")
      ->capture_default_str();
  cmd->add_option("--align-window-radius", o->align_window_radius,
                  "patchmatch: patch half side of that quick pass, px")
      ->capture_default_str();
  cmd->add_flag("!--no-subject", o->use_subject,
                "Match every pixel, not only those whose ray meets the subject's sphere");
  cmd->add_flag("--bench", *bench, "Print pixel x hypothesis x view evaluations per second");
  cmd->callback([=]() {
    if (*views >= 0) o->patch_match.num_sources = o->sweep.num_sources = *views;
    if (*best_k >= 0) o->patch_match.best_k = o->sweep.best_k = *best_k;
    if (*max_cost >= 0) o->patch_match.max_cost = o->sweep.max_cost = *max_cost;
    StageTimer timer("depth");
    const DepthStageSummary s = RunDepthStage(*o);
    Record(o->workspace,
           {{"method", o->method},
            {"max_image_size", o->max_image_size},
            {"views", o->method == "sweep" ? o->sweep.num_sources : o->patch_match.num_sources},
            {"min_consistent", o->consistency.min_consistent},
            {"consistent_px", o->consistency.max_reprojection_px},
            {"strict_consistency", !o->consistency.fewer_for_few_sources},
            {"max_cost", o->method == "sweep" ? o->sweep.max_cost : o->patch_match.max_cost},
            {"window_radius", o->patch_match.window_radius},
            {"window_step", o->patch_match.window_step},
            {"far_directions", o->patch_match.fine_far_directions},
            {"geometric_far_directions", o->patch_match.geometric_far_directions},
            {"geometric_iterations", o->patch_match.geometric_iterations},
            {"align_views", o->align_views},
            {"align_max_size", o->align_max_size},
            {"align_window_radius", o->align_window_radius},
            {"refine_poses", o->refine_poses},
            {"refine_focal", o->refinement.refine_focal},
            {"poses_refined", s.refinement.refined},
            {"focal_scales", s.refinement.focal_scales},
            {"refinement_residual_px", s.refinement.residual_median_px},
            {"range", s.range_source},
            {"skipped", s.skipped}},
           timer);
    std::printf("depth: %d depth maps (%zu views skipped), range from %s, %.1f s -> %s/dense/stereo\n",
                s.views, s.skipped.size(), s.range_source.c_str(), s.seconds, o->workspace.c_str());
    if (*bench) {
      std::printf("depth --bench: %s, %.1f M pixel x hypothesis x view evaluations per second "
                  "(%d threads)\n",
                  o->method.c_str(), s.evaluations_per_second / 1e6, cv::getNumThreads());
    }
  });
}

void AddFuse(CLI::App& app) {
  auto* cmd = app.add_subcommand("fuse", "Fuse depth maps into an oriented, coloured point cloud");
  auto o = std::make_shared<FusionOptions>();
  cmd->add_option("--workspace", o->workspace, "Workspace with dense/ from depth")->required();
  cmd->add_option("--depth-type", o->depth_type, "geometric or photometric")->capture_default_str();
  cmd->add_option("--min-frustum-fraction", o->min_frustum_fraction,
                  "Keep points inside the images of at least this fraction of the views (0: all)")
      ->capture_default_str();
  cmd->add_option("--min-views", o->min_views, "Views that must agree on a point")
      ->capture_default_str();
  cmd->add_option("--min-view-share", o->min_view_share,
                  "And this share of the views facing it (0: the count alone)")
      ->capture_default_str();
  cmd->add_option("--facing-angle", o->facing_deg,
                  "A view faces a point within this angle of its normal, degrees")
      ->capture_default_str();
  cmd->add_option("--max-reprojection", o->max_reprojection_px, "Pixels")->capture_default_str();
  cmd->add_option("--max-relative-depth", o->max_relative_depth, "Fraction of the depth")
      ->capture_default_str();
  cmd->add_option("--max-normal-angle", o->max_normal_deg, "Degrees")->capture_default_str();
  cmd->callback([=]() {
    StageTimer timer("fuse");
    const FusionSummary s = RunFusion(*o);
    Record(o->workspace,
           {{"depth_type", o->depth_type},
            {"min_views", o->min_views},
            {"min_view_share", o->min_view_share},
            {"facing_deg", o->facing_deg},
            {"points", s.points},
            {"lookups", s.lookups},
            {"skipped_turned_away", s.skipped_turned_away}},
           timer);
    std::printf("fuse: %ld points from %d depth maps (%ld outside the subject dropped) in %.1f s "
                "-> %s/fused.ply\n",
                static_cast<long>(s.points), s.views, static_cast<long>(s.outside_subject),
                s.seconds, o->workspace.c_str());
  });
}

void AddFit(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "fit", "Fit the 3D Morphable Model (Ceres); regularize the fused cloud; metric scale");
  auto o = std::make_shared<FitStageOptions>();
  auto bench = std::make_shared<bool>(false);
  cmd->add_option("--workspace", o->workspace, "Workspace with landmarks3d.txt (and fused.ply)")
      ->required();
  cmd->add_option("--model", o->model_path, ModelHelp("3DMM HDF5 file"));
  cmd->add_option("--scale-from", o->scale_from,
                  "model: rescale the workspace so the fitted model is metric; none")
      ->capture_default_str();
  cmd->add_option("--identity-modes", o->fit.identity_modes, "Identity coefficients fitted")
      ->capture_default_str();
  cmd->add_option("--expression-modes", o->fit.expression_modes, "Expression coefficients fitted")
      ->capture_default_str();
  cmd->add_option("--max-points", o->fit.max_points, "Fused points used (subsampled beyond)")
      ->capture_default_str();
  cmd->add_option("--max-distance", o->regularize.max_distance,
                  "Fused points farther from the fitted face are dropped, m")
      ->capture_default_str();
  cmd->add_option("--max-fill-distance", o->regularize.max_fill_distance,
                  "Holes are filled from the fitted face only this close to fused points, m")
      ->capture_default_str();
  cmd->add_option("--max-rim-residual", o->regularize.max_rim_residual,
                  "... and only where the fused point nearest the hole lies this close to the "
                  "fitted face, m")
      ->capture_default_str();
  cmd->add_option("--rim-radius", o->regularize.rim_radius,
                  "> 0: the median residual of the fused points within this radius of the one "
                  "nearest to a hole decides, m")
      ->capture_default_str();
  cmd->add_option("--fill-forehead", o->regularize.fill_forehead,
                  "Holes are filled on the forehead above the fitted region up to this fraction "
                  "of the nasion-to-chin distance (0: the fitted region only)")
      ->capture_default_str();
  cmd->add_flag("!--no-nonrigid", o->fit.nonrigid, "Skip the per-vertex refinement");
  cmd->add_flag("!--no-regularize", o->regularize_cloud, "Do not write fused_regularized.ply");
  cmd->add_flag("--bench", *bench, "Print the fit's time");
  cmd->callback([=]() {
    StageTimer timer("fit");
    const FitStageSummary s = RunFitStage(*o);
    Record(o->workspace, {{"model", o->model_path}, {"scale_from", o->scale_from},
                          {"identity_modes", o->fit.identity_modes},
                          {"expression_modes", o->fit.expression_modes},
                          {"scale", s.fit.world_from_model.scale},
                          {"scale_stddev", s.fit.scale_stddev}},
           timer);
    std::printf("fit: scale %.5f +- %.5f, landmark RMS %.2f mm, point RMS %.3f mm (%d matches); "
                "regularize: %ld dropped, %ld added -> %s/fit\n",
                s.fit.world_from_model.scale, s.fit.scale_stddev, 1000 * s.fit.landmark_rms,
                1000 * s.fit.refined_point_rms, s.fit.correspondences,
                static_cast<long>(s.regularize.dropped), static_cast<long>(s.regularize.added),
                o->workspace.c_str());
    if (s.applied_scale != 1) {
      std::printf("fit: workspace multiplied by %.6f; it is now in metres\n", s.applied_scale);
    }
    if (*bench) std::printf("fit --bench: %.2f s for the fit alone\n", s.fit.seconds);
  });
}

void AddMesh(CLI::App& app) {
  auto* cmd = app.add_subcommand("mesh", "CGAL surface reconstruction and OpenMesh clean-up");
  auto o = std::make_shared<MeshStageOptions>();
  cmd->add_option("--workspace", o->workspace, "Workspace with fused(_regularized).ply")->required();
  cmd->add_option("--input", o->input, "Point cloud (default: WS/fused_regularized.ply or fused.ply)");
  cmd->add_option("--method", o->mesh.method, "advancing_front or poisson")->capture_default_str();
  cmd->add_option("--grid", o->mesh.grid,
                  "Thin input points to one per cell of this size (0: none; < 0: automatic)")
      ->capture_default_str();
  cmd->add_option("--max-points", o->mesh.max_points, "Automatic grid: at most this many points")
      ->capture_default_str();
  cmd->add_option("--trim", o->mesh.trim_spacings, "Cut faces this many spacings from the data")
      ->capture_default_str();
  cmd->add_option("--max-edge", o->mesh.max_edge_spacings,
                  "Cut faces with an edge longer than this many spacings")
      ->capture_default_str();
  cmd->add_option("--max-hole-edges", o->mesh.max_hole_edges, "Fill holes up to this many edges")
      ->capture_default_str();
  cmd->add_option("--outliers", o->mesh.outlier_fraction,
                  "Fraction of points, the farthest from their neighbours, removed before meshing")
      ->capture_default_str();
  cmd->add_option("--outlier-spacings", o->mesh.outlier_spacings,
                  "... only those farther than this many average spacings from them")
      ->capture_default_str();
  cmd->add_option("--jet-neighbours", o->mesh.smooth_neighbours,
                  "Points smoothed onto jets over this many neighbours (0: no smoothing)")
      ->capture_default_str();
  cmd->add_option("--smooth", o->mesh.taubin_iterations, "Taubin smoothing iterations")
      ->capture_default_str();
  cmd->add_option("--faces", o->mesh.target_faces, "Decimate to this many faces (0: keep all)")
      ->capture_default_str();
  // `run` meshes in a process of its own and records the stage itself (hidden: not for users).
  auto no_record = std::make_shared<bool>(false);
  cmd->add_flag("--no-record", *no_record, "Do not append to WS/run.json")->group("");
  cmd->callback([=]() {
    StageTimer timer("mesh");
    const MeshSummary s = RunMeshStage(*o);
    if (!*no_record) {
      Record(o->workspace, {{"method", o->mesh.method}, {"grid", s.grid}, {"faces", s.faces},
                            {"holes_filled", s.holes_filled}, {"manifold", s.manifold}},
             timer);
    }
    std::printf("mesh: %ld faces, %ld vertices from %ld points (grid %.3g; %ld trimmed, %ld long "
                "cut, %ld holes filled, %s) in %.1f s -> %s/mesh/mesh.ply\n",
                static_cast<long>(s.faces), static_cast<long>(s.vertices),
                static_cast<long>(s.used_points), s.grid, static_cast<long>(s.faces_trimmed),
                static_cast<long>(s.long_faces_cut),
                static_cast<long>(s.holes_filled), s.manifold ? "manifold" : "NOT manifold",
                s.seconds, o->workspace.c_str());
  });
}

void AddFrames(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "frames", "Keyframes of a walk-around video: sharp frames spread evenly over the walk");
  auto o = std::make_shared<FramesStageOptions>();
  auto workspace = std::make_shared<std::string>();
  cmd->add_option("video", o->video_path, "The video (.mp4 .mov .m4v .avi .mkv .webm)")->required();
  cmd->add_option("--workspace", *workspace, "Workspace: writes frames/ and frames.json")
      ->required();
  cmd->add_option("--frames", o->keyframes.frames, "Keyframes to take")->capture_default_str();
  cmd->add_option("--blur-ratio", o->keyframes.blur_min_ratio,
                  "Frames below this fraction of the median sharpness around them are blurred")
      ->capture_default_str();
  AddModelOptions(cmd, &o->model_path, "3DMM HDF5: the face's yaw sets the viewpoint");
  cmd->callback([=]() {
    StageTimer timer("frames");
    EnsureWritableDir(*workspace);
    o->model_path = ResolveModelPath(o->model_path);
    o->out_dir = JoinPath(*workspace, "frames");
    o->frames_json = JoinPath(*workspace, "frames.json");
    const FramesSummary s = RunFramesStage(*o);
    Record(*workspace, {{"video", o->video_path}, {"frames", o->keyframes.frames}}, timer);
    std::printf("frames: %d keyframes of %d frames (%d blurred) in %.1f s -> %s\n", s.chosen,
                s.decoded, s.blurred, s.seconds, o->out_dir.c_str());
  });
}

void AddRun(CLI::App& app) {
  auto* cmd = app.add_subcommand("run", "The whole pipeline over one capture, resumable");
  auto o = std::make_shared<RunOptions>();
  cmd->add_option("images", o->images_dir,
                  "Folder of photos, or a walk-around video (.mp4 .mov .m4v .avi .mkv .webm)")
      ->required();
  cmd->add_option("--workspace", o->workspace, "Workspace folder")->required();
  cmd->add_option("--frames", o->video_frames, "With a video: keyframes to take")
      ->capture_default_str();
  cmd->add_option("--calibration", o->calibration_dir, "Chessboard photos: calibrate first");
  cmd->add_option("--camera", o->camera_json, "camera.json from an earlier calibration");
  cmd->add_option("--cameras-from", o->cameras_from,
                  "colmap (structure from motion), import, or a rig's fixed cameras: an earlier "
                  "workspace or a COLMAP model (photos matched by name; no structure from motion)")
      ->capture_default_str();
  cmd->add_option("--import", o->import_path, "With import: COLMAP model folder or transforms.json");
  AddModelOptions(cmd, &o->model_path, "3DMM HDF5: face-aware cameras, masks, fit, metric scale");
  cmd->add_option("--sfm-init", o->sfm_init,
                  "auto (COLMAP, then the face when COLMAP registers too few), colmap or "
                  "landmarks")
      ->capture_default_str();
  AddExpressionOptions(cmd, &o->expression_change, &o->min_expression_gain);
  cmd->add_option("--holdout", o->holdout, "Keep every K-th view for evaluation only")
      ->capture_default_str();
  cmd->add_option("--from", o->from_stage, "First stage to run");
  cmd->add_option("--to", o->to_stage, "Last stage to run");
  cmd->add_flag("--force", o->force, "Rerun stages even when up to date");
  cmd->add_option("--reference", o->reference_mesh, "Ground-truth mesh for geometry figures");
  cmd->add_option("--reference-cameras", o->reference_cameras,
                  "The reference's cameras: align the reconstruction to them first");
  cmd->add_option("--eval-masks", o->eval_masks_dir, "Masks (NAME.png) for image figures");
  cmd->add_option("--max-image-size", o->max_image_size, "Longer image side, px")
      ->capture_default_str();
  cmd->add_option("--depth-mask-region", o->depth_mask_region,
                  "The model's region the depth maps cover (face: with sides, ears, neck and "
                  "scalp; face_narrow: the region measured)")
      ->capture_default_str();
  cmd->footer(PipelineStagesHelp());
  cmd->callback([=]() {
    std::error_code ec;
    o->executable = std::filesystem::read_symlink("/proc/self/exe", ec).string();
    const RunSummary s = RunPipeline(*o);
    std::printf("%-10s %-60s %8s\n", "stage", "status", "seconds");
    for (const auto& st : s.stages) {
      std::printf("%-10s %-60s %8.1f\n", st.name.c_str(), st.status.c_str(), st.seconds);
    }
    if (s.report.contains("images")) {
      std::printf(
          "held-out views: PSNR %.2f dB, SSIM %.4f, %.1f %% of the masks covered "
          "(%.2f dB on the covered pixels) (Embree)\n",
          s.report["images"]["psnr_mean"].get<double>(),
          s.report["images"]["ssim_mean"].get<double>(),
          100 * s.report["images"].value("coverage_mean", 1.0),
          s.report["images"].value("psnr_covered_mean", 0.0));
    }
    if (s.report.contains("geometry")) {
      std::printf("geometry: accuracy median %.3f mm, recall %.3f at 1 mm\n",
                  s.report["geometry"]["accuracy_median_mm"].get<double>(),
                  s.report["geometry"]["recall_1mm"].get<double>());
    }
    if (!s.report_path.empty()) std::printf("report: %s\n", s.report_path.c_str());
  });
}

void PrintBatch(const std::vector<BatchEntry>& entries, const std::string& out_dir) {
  int failed = 0, unfinished = 0;
  std::printf("%-24s %-9s %8s %9s %7s %9s %9s %s\n", "capture", "status", "seconds", "PSNR dB",
              "SSIM", "covered", "acc. mm", "job");
  for (const BatchEntry& e : entries) {
    failed += e.status == "failed" || e.status == "cancelled";
    unfinished += e.status == "pending" || e.status == "running";
    std::printf("%-24s %-9s %8.1f %9s %7s %9s %9s %s %s\n", e.name.c_str(), e.status.c_str(),
                e.seconds, e.has_images ? std::to_string(e.psnr).substr(0, 6).c_str() : "-",
                e.has_images ? std::to_string(e.ssim).substr(0, 6).c_str() : "-",
                e.has_images ? std::to_string(100 * e.coverage).substr(0, 5).c_str() : "-",
                e.has_geometry ? std::to_string(e.accuracy_median_mm).substr(0, 6).c_str() : "-",
                e.job_id.c_str(), e.error.c_str());
  }
  std::printf("batch: %zu captures, %d failed or cancelled, %d not finished -> %s/summary.html\n",
              entries.size(), failed, unfinished, out_dir.c_str());
}

void AddBatch(CLI::App& app) {
  auto* cmd = app.add_subcommand("batch", "One run per capture folder, one summary table");
  auto o = std::make_shared<BatchOptions>();
  auto collect = std::make_shared<std::string>();
  auto no_wait = std::make_shared<bool>(false);
  cmd->add_option("captures", o->captures_dir, "Folder whose sub-folders are captures");
  cmd->add_option("--out", o->out_dir, "Folder of workspaces and summary.csv / .json / .html");
  cmd->add_option("--scheduler", o->scheduler,
                  "local (this machine, --jobs at once) or slurm (one job array, a task per "
                  "capture)")
      ->capture_default_str();
  cmd->add_option("--jobs", o->jobs, "local: captures run at the same time")->capture_default_str();
  cmd->add_option("--partition", o->slurm.partition,
                  "slurm: the partition (default: the cluster's)");
  cmd->add_option("--max-parallel", o->slurm.max_parallel,
                  "slurm: tasks running at once (0: as many as the cluster allows)")
      ->capture_default_str();
  cmd->add_option("--cpus-per-task", o->slurm.cpus_per_task, "slurm: CPUs per capture")
      ->capture_default_str();
  cmd->add_flag("--no-wait", *no_wait,
                "slurm: return once submitted; 'facemvs batch --collect OUT' writes the summary");
  cmd->add_option(
      "--collect", *collect,
      "Write the summary of the batch in this OUT folder as it stands (no captures run)");
  cmd->add_flag("--resume", o->resume,
                "Run only the captures without a finished result (failed, cancelled, new)");
  cmd->add_option(
         "--cameras-from", o->run.cameras_from,
         "colmap (each capture recovers its cameras), or a rig: an earlier workspace or "
         "a COLMAP model whose fixed cameras every capture reuses (photos matched by name)")
      ->capture_default_str();
  AddModelOptions(cmd, &o->run.model_path, "3DMM HDF5 for every capture");
  cmd->add_option("--holdout", o->run.holdout, "Keep every K-th view for evaluation only")
      ->capture_default_str();
  cmd->add_option("--camera", o->run.camera_json, "camera.json for every capture");
  cmd->add_option("--max-image-size", o->run.max_image_size, "Longer image side, px")
      ->capture_default_str();
  cmd->add_option("--frames", o->run.video_frames, "Captures that are a video: keyframes to take")
      ->capture_default_str();
  AddExpressionOptions(cmd, &o->run.expression_change, &o->run.min_expression_gain);
  cmd->callback([=]() {
    if (!collect->empty()) {
      if (!o->captures_dir.empty() || o->resume) {
        ThrowError("batch --collect OUT takes no captures folder and no --resume.");
      }
      PrintBatch(CollectBatch(*collect, false), *collect);
      return;
    }
    if (o->captures_dir.empty() || o->out_dir.empty()) {
      ThrowError("batch needs a captures folder and --out (or --collect OUT).");
    }
    o->wait = !*no_wait;
    std::error_code ec;
    o->run.executable = std::filesystem::read_symlink("/proc/self/exe", ec).string();
    StageTimer timer("batch");
    const std::vector<BatchEntry> entries = RunBatch(*o);
    Record(o->out_dir,
           {{"captures", o->captures_dir},
            {"scheduler", o->scheduler},
            {"jobs", o->jobs},
            {"partition", o->slurm.partition},
            {"max_parallel", o->slurm.max_parallel},
            {"cpus_per_task", o->slurm.cpus_per_task},
            {"wait", o->wait},
            {"resume", o->resume},
            {"cameras_from", o->run.cameras_from},
            {"model", o->run.model_path},
            {"holdout", o->run.holdout},
            {"max_image_size", o->run.max_image_size}},
           timer);
    if (!o->wait) {
      std::printf(
          "batch: submitted; 'facemvs batch --collect %s' writes the summary when they "
          "finish\n",
          o->out_dir.c_str());
    }
    PrintBatch(entries, o->out_dir);
  });
  // What a scheduler's task runs: one capture of the batch in OUT (hidden from --help).
  auto* task = app.add_subcommand("batch-task", "One capture of a batch (run by a scheduler)");
  task->group("");
  auto out = std::make_shared<std::string>();
  auto index = std::make_shared<int>(-1);
  task->add_option("out", *out, "The batch's OUT folder")->required();
  task->add_option("index", *index, "The capture's index in OUT/batch.json")->required();
  task->callback([=]() {
    const BatchEntry e = RunBatchTask(*out, *index);
    if (e.status != "ok") ThrowError("batch: capture '", e.name, "' failed: ", e.error);
  });
}

void AddDemo(CLI::App& app) {
  auto* cmd = app.add_subcommand("demo", "Synthesize the built-in head and measure it end to end");
  auto o = std::make_shared<DemoOptions>();
  cmd->add_option("--out", o->out_dir, "Output folder")->capture_default_str();
  cmd->add_option("--views", o->views, "Number of views")->capture_default_str();
  AddModelOptions(cmd, &o->model_path,
                  "3DMM whose identity is the subject and is fitted back (--no-model: the "
                  "procedural head)");
  cmd->callback([=]() { RunDemo(*o); });
}

void AddTexture(CLI::App& app) {
  auto* cmd = app.add_subcommand("texture", "Multi-view texture atlas: OBJ, PNG and glTF");
  auto o = std::make_shared<TextureStageOptions>();
  cmd->add_option("--workspace", o->workspace, "Workspace with mesh/mesh.ply and cameras")->required();
  cmd->add_option("--mesh", o->mesh_path, "Mesh to texture (default: WS/mesh/mesh.ply)");
  cmd->add_option("--out", o->out_dir, "Output folder (default: WS/texture)");
  cmd->add_option("--resolution", o->texture.resolution_factor,
                  "Texels per photo pixel of the best view")->capture_default_str();
  cmd->add_option("--max-size", o->texture.atlas.max_size, "Largest atlas side, texels")->capture_default_str();
  cmd->add_option("--views", o->texture.views_per_face, "Views blended per face")->capture_default_str();
  cmd->add_option("--padding", o->texture.padding, "Texels filled around each chart")->capture_default_str();
  cmd->add_option("--min-cos", o->texture.min_cos, "Views at a steeper angle to the surface are not used")
      ->capture_default_str();
  cmd->add_flag("!--no-leveling", o->texture.level_colors, "Do not equalize colours across views");
  cmd->add_flag("!--no-vignetting", o->texture.vignetting,
                "Level exposure only, without the lens's vignetting");
  cmd->add_flag("!--no-3dmm", o->texture_3dmm, "Do not texture fit/face_3dmm.obj");
  cmd->callback([=]() {
    StageTimer timer("texture");
    const TextureSummary s = RunTextureStage(*o);
    Record(o->workspace,
           {{"resolution", o->texture.resolution_factor},
            {"views", o->texture.views_per_face},
            {"leveling", o->texture.level_colors},
            {"vignetting", o->texture.vignetting},
            {"atlas_size", s.atlas_size},
            {"charts", s.charts}},
           timer);
    std::printf("texture: %d charts (%d conformal), atlas %dx%d at %.1f texels/mm, %.0f%% used, "
                "%.1f%% of texels unseen, in %.1f s -> %s\n",
                s.charts, s.conformal_charts, s.atlas_size, s.atlas_size, s.texels_per_metre / 1000,
                100 * s.coverage, 100 * s.unseen_fraction, s.seconds,
                (o->out_dir.empty() ? o->workspace + "/texture" : o->out_dir).c_str());
  });
}

int Main(int argc, char** argv) {
  InstallInterruptHandler();
  CLI::App app{"facemvs: photographs of a face to a metric, textured 3D face, with a measured "
               "quality report. CPU only."};
  app.require_subcommand(1);
  bool verbose = false, quiet = false;
  app.add_flag("-v,--verbose", verbose, "Debug output");
  app.add_flag("-q,--quiet", quiet, "Warnings and errors only");
  app.set_version_flag("--version", std::string("facemvs ") + FACEMVS_VERSION + " (" +
                                        FACEMVS_GIT_COMMIT + ")");
  app.parse_complete_callback([&]() {
    SetLogLevel(verbose ? LogLevel::kDebug : quiet ? LogLevel::kWarning : LogLevel::kInfo);
    // Ceres's warnings (a step Levenberg-Marquardt retries) are not the user's to act on.
    FLAGS_logtostderr = true;
    FLAGS_minloglevel = verbose ? google::GLOG_INFO : google::GLOG_ERROR;
    if (!google::IsGoogleLoggingInitialized()) google::InitGoogleLogging("facemvs");
  });
  AddCalibrate(app);
  AddSfm(app);
  AddImport(app);
  AddExport(app);
  AddLandmarks(app);
  AddMask(app);
  AddDepth(app);
  AddFuse(app);
  AddFit(app);
  AddMesh(app);
  AddTexture(app);
  AddRender(app);
  AddEval(app);
  AddRun(app);
  AddSynth(app);
  AddFrames(app);
  AddDemo(app);
  AddBatch(app);
  std::string command;
  for (int i = 1; i < argc && command.empty(); ++i) {
    if (argv[i][0] != '-') command = argv[i];
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "facemvs: %s (see 'facemvs %s--help').\n", e.what(),
                 command.empty() ? "" : (command + " ").c_str());
    return 2;
  } catch (const Error& e) {
    // Stage messages may already name their stage ("sfm: ...").
    const std::string message = e.what();
    if (!command.empty() && message.rfind(command + ": ", 0) == 0) {
      std::fprintf(stderr, "facemvs %s\n", message.c_str());
    } else {
      std::fprintf(stderr, "facemvs %s: %s\n", command.c_str(), message.c_str());
    }
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "facemvs %s: unexpected failure: %s\n", command.c_str(), e.what());
    return 1;
  }
  return 0;
}

}  // namespace
}  // namespace facemvs

int main(int argc, char** argv) { return facemvs::Main(argc, argv); }
