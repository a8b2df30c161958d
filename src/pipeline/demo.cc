// The built-in example: synthesize an identity of the shipped face model (or the procedural
// head without one) and reconstruct it with the whole pipeline, measured on held-out views,
// against the true head, and by the fitted model's scale against the true (metric) one.
#include <chrono>
#include <cstdio>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/run_record.h"
#include "facemvs/eval/report.h"
#include "facemvs/morph/morphable_model.h"
#include "facemvs/pipeline/commands.h"
#include "facemvs/pipeline/run.h"
#include "facemvs/pipeline/versions.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

constexpr uint32_t kDemoIdentity = 7;

}  // namespace

void DemoOptions::Check() const {
  if (out_dir.empty()) ThrowError("demo needs an output folder (--out).");
  if (views < 3 || views > 200) ThrowError("demo --views must be 3 to 200.");
}

std::string RunDemo(const DemoOptions& options) {
  options.Check();
  EnsureWritableDir(options.out_dir);
  const std::string capture = JoinPath(options.out_dir, "capture");
  const auto start = std::chrono::steady_clock::now();
  SynthOptions synth;
  synth.out_dir = capture;
  synth.views = options.views;
  synth.width = options.width;
  synth.height = options.height;
  synth.calibration_views = 0;
  const std::string model = ResolveModelPath(options.model_path);
  SynthSubject subject;
  if (model.empty()) {
    subject = MakeBuiltinSubject();
  } else {
    ModelSubjectOptions m;
    m.model_path = model;
    m.identity_seed = kDemoIdentity;
    subject = MakeModelSubject(m);
  }
  const std::string what = model.empty() ? "the procedural head"
                                         : StrCat("identity ", kDemoIdentity, " of the face model");
  LogInfo("demo: synthesizing ", what, " (", options.views, " views, ", options.width, "x",
          options.height, ")");
  RunSynth(synth, subject);

  // The whole pipeline on the photos, with the true cameras (no chessboards: the demo needs
  // nothing outside facemvs), every fourth view held out for evaluation.
  RunOptions run;
  run.images_dir = JoinPath(capture, "images");
  run.workspace = JoinPath(options.out_dir, "workspace");
  run.cameras_from = "import";
  run.import_path = JoinPath(capture, "sparse");
  run.holdout = 4;
  run.reference_mesh = JoinPath(capture, "truth/mesh.obj");
  // Held-out photos are measured over their face masks (from the held-out cameras and the
  // 3D landmarks, as for real photos), the pixels the mesh misses counted.
  run.model_path = model.empty() ? "none" : model;
  const RunSummary summary = RunPipeline(run);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("facemvs demo: %s, %d views (%d held out), %.0f s\n", what.c_str(), options.views,
              options.views / 4, seconds);
  for (const auto& st : summary.stages) {
    std::printf("  %-10s %s\n", st.name.c_str(), st.status.c_str());
  }
  const nlohmann::json& r = summary.report;
  if (r.contains("images")) {
    std::printf(
        "  held-out views: PSNR %.2f dB, SSIM %.4f, %.1f %% of the face masks covered "
        "(Embree); PSNR %.2f dB (OSMesa)\n",
        r["images"]["psnr_mean"].get<double>(), r["images"]["ssim_mean"].get<double>(),
        100 * r["images"]["coverage_mean"].get<double>(),
        r["images_osmesa"]["psnr_mean"].get<double>());
  }
  if (r.contains("geometry")) {
    std::printf(
        "  mesh against the true head: accuracy median %.3f mm, mean %.3f mm, recall %.3f "
        "at 1 mm\n",
        r["geometry"]["accuracy_median_mm"].get<double>(),
        r["geometry"]["accuracy_mean_mm"].get<double>(), r["geometry"]["recall_1mm"].get<double>());
  }
  const std::string fit_json = JoinPath(run.workspace, "fit/fit.json");
  if (FileExists(fit_json)) {
    // The subject is metric and the fit sees no camera scale: the fitted scale is the metric
    // scale a capture without calibration would get, and 1 is the truth.
    const auto fit = nlohmann::json::parse(ReadFileToString(fit_json));
    const double scale = fit["scale"].get<double>();
    std::printf(
        "  3DMM fit: metric scale %.4f +- %.4f, %+.2f %% from the truth; landmark RMS "
        "%.2f mm; the model's own topology, textured: %s\n",
        scale, fit["scale_stddev"].get<double>(), 100 * (scale - 1),
        fit["landmarks"]["rms_mm"].get<double>(),
        JoinPath(run.workspace, "texture/face_3dmm.obj").c_str());
  }
  const std::string html = JoinPath(run.workspace, "eval/report.html");
  std::printf("report: %s\n", html.c_str());
  return summary.report_path;
}

}  // namespace facemvs
