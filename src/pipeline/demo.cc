// The built-in example: synthesize the procedural head, render it back with both renderers,
// and measure photos against renders. It grows into the whole pipeline as stages land.
#include <cstdio>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/run_record.h"
#include "facemvs/eval/report.h"
#include "facemvs/pipeline/commands.h"
#include "facemvs/pipeline/versions.h"
#include "facemvs/synth/synth.h"

namespace facemvs {

void DemoOptions::Check() const {
  if (out_dir.empty()) ThrowError("demo needs an output folder (--out).");
  if (views < 3 || views > 200) ThrowError("demo --views must be 3 to 200.");
}

std::string RunDemo(const DemoOptions& options) {
  options.Check();
  EnsureWritableDir(options.out_dir);
  const nlohmann::json versions = BuildVersions();
  const nlohmann::json demo_options = {
      {"views", options.views}, {"width", options.width}, {"height", options.height}};
  const std::string capture = JoinPath(options.out_dir, "capture");

  StageTimer synth_timer("synth");
  SynthOptions synth;
  synth.out_dir = capture;
  synth.views = options.views;
  synth.width = options.width;
  synth.height = options.height;
  synth.calibration_views = 0;
  LogInfo("demo: synthesizing the built-in head (", options.views, " views, ", options.width, "x",
          options.height, ")");
  RunSynth(synth, MakeBuiltinSubject());
  AppendRunRecord(options.out_dir, versions, demo_options, synth_timer.Stop());

  nlohmann::json report = nlohmann::json::object();
  for (RendererType type : {RendererType::kEmbree, RendererType::kOSMesa}) {
    const std::string name = RendererTypeName(type);
    StageTimer timer("render_" + name);
    RenderCommandOptions render;
    render.mesh_path = JoinPath(capture, "truth/mesh.obj");
    render.workspace = capture;
    render.out_dir = JoinPath(options.out_dir, "renders_" + name);
    render.renderer = type;
    render.render = synth.lighting;
    RunRender(render);
    AppendRunRecord(options.out_dir, versions, demo_options, timer.Stop());

    StageTimer eval_timer("eval_" + name);
    EvalCommandOptions eval;
    eval.photos_dir = JoinPath(capture, "images");
    eval.renders_dir = render.out_dir;
    eval.masks_dir = JoinPath(capture, "truth/masks");
    eval.out_json = JoinPath(options.out_dir, "eval_" + name + ".json");
    report["images_" + name] = RunEval(eval)["images"];
    AppendRunRecord(options.out_dir, versions, demo_options, eval_timer.Stop());
  }
  report["images"] = report["images_embree"];
  report["note"] =
      "Photos of the built-in head against renders of its true mesh. The demo does not run "
      "the reconstruction yet: sfm, landmarks, depth and fuse exist as commands; fit, mesh "
      "and texture are not built.";
  report["figures"] = {{{"title", "photo view_000"}, {"path", "capture/images/view_000.png"}},
                       {{"title", "Embree render"}, {"path", "renders_embree/view_000.png"}},
                       {{"title", "OSMesa render"}, {"path", "renders_osmesa/view_000.png"}}};
  const std::string report_path = JoinPath(options.out_dir, "report.json");
  WriteReport(report, report_path, JoinPath(options.out_dir, "report.html"));
  std::printf("facemvs demo: %d views of the built-in head\n", options.views);
  for (const char* name : {"embree", "osmesa"}) {
    const auto& images = report[std::string("images_") + name];
    std::printf("  photos vs %-6s renders: PSNR %.2f dB, SSIM %.4f\n", name,
                images["psnr_mean"].get<double>(), images["ssim_mean"].get<double>());
  }
  std::printf("report: %s\n", report_path.c_str());
  return report_path;
}

}  // namespace facemvs
