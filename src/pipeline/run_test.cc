#include "facemvs/pipeline/batch.h"
#include "facemvs/pipeline/run.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <opencv2/core.hpp>
#include <regex>

#include "expect_error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

// The built-in head end to end with true cameras and every fourth view held out, then a
// second run that finds every reconstruction stage up to date.
TEST(Run, BuiltinHeadEndToEndAndResume) {
  const fs::path dir = fs::temp_directory_path() / "run_builtin";
  fs::remove_all(dir);
  SynthOptions s;
  s.out_dir = (dir / "capture").string();
  s.calibration_views = 0;
  RunSynth(s, MakeBuiltinSubject());
  RunOptions o;
  o.images_dir = (dir / "capture/images").string();
  o.workspace = (dir / "ws").string();
  o.cameras_from = "import";
  o.import_path = (dir / "capture/sparse").string();
  o.holdout = 4;
  o.reference_mesh = (dir / "capture/truth/mesh.obj").string();
  o.model_path = "none";  // held-out photos measured over their landmark face masks
  const RunSummary first = RunPipeline(o);
  for (const char* stage : {"cameras", "depth", "fuse", "mesh", "texture", "render", "eval", "report"}) {
    EXPECT_EQ(StatusOfStage(first, stage), "ran") << stage;
  }
  EXPECT_EQ(StatusOfStage(first, "fit").rfind("skipped", 0), 0u);
  const nlohmann::json& r = first.report;
  const double psnr = r["images"]["psnr_mean"].get<double>();
  const double accuracy = r["geometry"]["accuracy_median_mm"].get<double>();
  const double recall = r["geometry"]["recall_1mm"].get<double>();
  std::printf("built-in head, 18 of 24 views: held-out PSNR %.2f dB (OSMesa %.2f; covered pixels "
              "%.2f dB, %.3f covered, SSIM %.3f), accuracy median %.3f mm, recall %.3f\n",
              psnr, r["images_osmesa"]["psnr_mean"].get<double>(),
              r["images"]["psnr_covered_mean"].get<double>(),
              r["images"]["coverage_mean"].get<double>(), r["images"]["ssim_mean"].get<double>(),
              accuracy, recall);
  EXPECT_EQ(r["images"]["views"].get<int>(), 6);
  // Textured renders of the views no stage saw, over their face masks (3 views) and, where the
  // egg-shaped head shows no face, GrabCut masks from the sparse points (3). The 1-8 % of a mask
  // the mesh misses (its trimmed rim) count as black and dominate the figure (measured: 24.3
  // dB; 41-44 dB on the covered pixels alone). Since the GrabCut masks keep the sparsely
  // featured sides (about 20 % larger, still within 0.2 % of the true silhouette) coverage is
  // 0.944 and SSIM 0.915 (0.95 and 0.93 before, on smaller masks). Since their discs are 1.5
  // point spacings: 27.68 dB. Since the photos and the renders integrate their pixels (2 x 2
  // samples each): 29.14 dB, 0.980 covered, SSIM 0.960, covered pixels 39.05 dB (a pixel
  // half covered now counts, its missed half black against the photo's background).
  EXPECT_GE(psnr, 27.0);
  EXPECT_GE(r["images_osmesa"]["psnr_mean"].get<double>(), 27.0);
  EXPECT_GE(r["images"]["psnr_covered_mean"].get<double>(), 37.0);
  EXPECT_GE(r["images"]["ssim_mean"].get<double>(), 0.93);
  EXPECT_GE(r["images"]["coverage_mean"].get<double>(), 0.95);
  // The evaluation masks, made without the mesh, hold no background: any that did would count
  // against the mesh (face masks lie inside the silhouette by design). The GrabCut masks of
  // view_003, 019 and 023 leave out what no sparse point reaches, the smooth dark side of the
  // head: measured 66.6, 32.7 and 55.3 % of the true silhouette (not cut to the hull and with
  // discs of 2.5 spacings: 63.5, 21.5 and 51.3 %), and so flatter the mesh there.
  for (const std::string name : {"view_003", "view_007", "view_011", "view_015", "view_019",
                                 "view_023"}) {
    const cv::Mat mask = ReadGrayImage((dir / "ws/eval/masks" / (name + ".png")).string());
    const cv::Mat truth = ReadGrayImage((dir / "capture/truth/masks" / (name + ".png")).string());
    const double extra =
        cv::countNonZero(mask & ~truth) / std::max(1.0, cv::countNonZero(mask) * 1.0);
    const double missed =
        cv::countNonZero(truth & ~mask) / std::max(1.0, cv::countNonZero(truth) * 1.0);
    std::printf("%s: evaluation mask %.2f %% beyond the true silhouette, %.1f %% of it left out\n",
                name.c_str(), 100 * extra, 100 * missed);
    EXPECT_LT(extra, 0.01) << name;
    EXPECT_LT(missed, 0.7) << name;
  }
  EXPECT_LE(accuracy, 0.1);
  EXPECT_GE(recall, 0.9);
  // Held-out views stay out of the reconstruction.
  const SparseModel used = ReadSparseModelText((dir / "ws/sparse").string());
  EXPECT_EQ(used.images.size(), 18u);
  for (const auto& [id, image] : used.images) EXPECT_NE(image.name, "view_003.png");
  // The page, one folder that opens from disk: every image, script and link it names
  // resolves inside WS/eval.
  const std::string html = ReadFileToString((dir / "ws/eval/report.html").string());
  const std::regex link("(?:src|href)=\"([^\"#][^\"]*)\"");
  int images = 0, links = 0;
  for (auto it = std::sregex_iterator(html.begin(), html.end(), link); it != std::sregex_iterator();
       ++it, ++links) {
    const std::string target = (*it)[1].str();
    EXPECT_EQ(target.find(".."), std::string::npos) << target << " leaves the report's folder";
    EXPECT_TRUE(fs::exists(dir / "ws/eval" / target)) << target;
  }
  for (size_t at = html.find("<img "); at != std::string::npos; at = html.find("<img ", at + 1)) {
    ++images;
  }
  EXPECT_GE(links, images);
  EXPECT_GE(images, 18 + 4);  // photo, render and error of 6 held-out views; depth, texture
  EXPECT_NE(html.find("PSNR"), std::string::npos);
  EXPECT_TRUE(fs::exists(dir / "ws/eval/js/three.min.js")) << "three.js copied beside the page";
  // Headless Chromium opens the page: no errors, every image loads, the 3D view draws the
  // mesh (SwiftShader's WebGL), and a screenshot is taken.
  const std::string page = "file://" + (dir / "ws/eval/report.html").string();
  const std::string dom = (dir / "dom.html").string(), shot = (dir / "report.png").string();
  const std::string chromium =
      "chromium --headless --no-sandbox --disable-gpu "
      "--virtual-time-budget=20000 ";
  ASSERT_EQ(std::system((chromium + "--dump-dom '" + page + "' > '" + dom + "' 2>/dev/null").c_str()), 0)
      << "chromium failed; scripts/setup.sh installs it";
  const std::string loaded = ReadFileToString(dom);
  const std::regex image_check("images: (\\d+) of (\\d+) loaded");
  std::smatch m;
  ASSERT_TRUE(std::regex_search(loaded, m, image_check)) << "the page's image check did not run";
  EXPECT_EQ(m[1].str(), m[2].str()) << "some figures did not load";
  EXPECT_EQ(std::stoi(m[2].str()), images - 1);  // all but the hidden still image
  EXPECT_NE(loaded.find("page errors: 0<"), std::string::npos)
      << "errors in the page: "
      << loaded.substr(std::min(loaded.size(), loaded.find("page errors")), 300);
  const std::regex drawn("3d view: drawn, (\\d+) of (\\d+) pixels");
  ASSERT_TRUE(std::regex_search(loaded, m, drawn)) << "the 3D view did not draw";
  EXPECT_GT(std::stod(m[1].str()), 0.02 * std::stod(m[2].str())) << "the 3D view is nearly blank";
  ASSERT_EQ(std::system((chromium + "--window-size=1280,3000 --screenshot='" + shot + "' '" +
                         page + "' > /dev/null 2>&1").c_str()),
            0);
  EXPECT_GT(fs::file_size(shot), 20000u);
  // run.json: every stage with wall and CPU time and peak memory.
  const auto record = nlohmann::json::parse(ReadFileToString((dir / "ws/run.json").string()));
  int with_memory = 0;
  for (const auto& st : record["stages"]) with_memory += st.contains("peak_memory_mib") ? 1 : 0;
  EXPECT_GE(with_memory, 10);

  const auto mesh_time = fs::last_write_time(dir / "ws/mesh/mesh.ply");
  const RunSummary second = RunPipeline(o);
  for (const char* stage : {"cameras", "landmarks", "depth", "fuse", "mesh", "render"}) {
    EXPECT_EQ(StatusOfStage(second, stage), "up to date") << stage;
  }
  EXPECT_EQ(fs::last_write_time(dir / "ws/mesh/mesh.ply"), mesh_time);
  EXPECT_DOUBLE_EQ(second.report["images"]["psnr_mean"].get<double>(), psnr);
  // A changed option reruns its stage and those after it whose inputs changed.
  RunOptions forced = o;
  forced.from_stage = "mesh";
  forced.force = true;
  const RunSummary third = RunPipeline(forced);
  EXPECT_EQ(StatusOfStage(third, "depth"), "skipped: outside --from/--to");
  EXPECT_EQ(StatusOfStage(third, "mesh"), "ran");
  fs::remove_all(dir);
}

TEST(Batch, TwoCapturesAndABrokenOne) {
  const fs::path dir = fs::temp_directory_path() / "batch";
  fs::remove_all(dir);
  for (const char* name : {"a_head", "b_head"}) {
    SynthOptions s;
    s.out_dir = (dir / "captures" / name).string();
    s.views = 12;
    s.width = 400, s.height = 300;
    s.calibration_views = 0;
    s.seed = name[0] == 'a' ? 1 : 2;
    RunSynth(s, MakeBuiltinSubject());
  }
  fs::create_directories(dir / "captures/c_empty");  // no images
  BatchOptions o;
  o.captures_dir = (dir / "captures").string();
  o.out_dir = (dir / "out").string();
  o.run.holdout = 4;
  o.run.model_path = "none";
  o.jobs = 2;
  const std::vector<BatchEntry> entries = RunBatch(o);
  ASSERT_EQ(entries.size(), 3u);
  EXPECT_EQ(entries[0].status, "ok");
  EXPECT_EQ(entries[1].status, "ok");
  EXPECT_EQ(entries[2].status, "failed");
  EXPECT_FALSE(entries[2].error.empty());
  EXPECT_TRUE(entries[0].has_images && entries[0].has_geometry);
  const std::string csv = ReadFileToString((dir / "out/summary.csv").string());
  std::printf("%s", csv.c_str());
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 4);
  EXPECT_NE(csv.find("\"c_empty\",failed"), std::string::npos);
  EXPECT_EQ(csv.rfind("capture,status,seconds,psnr_db,ssim,coverage,psnr_covered_db,", 0), 0u);
  EXPECT_GT(entries[0].coverage, 0);
  EXPECT_LE(entries[0].coverage, 1);
  EXPECT_GE(entries[0].psnr_covered, entries[0].psnr);
  fs::remove_all(dir);
}

TEST(Run, BadOptions) {
  RunOptions o;
  o.workspace = (fs::temp_directory_path() / "run_bad").string();
  o.images_dir = "/no/such/folder";
  ExpectErrorContaining([&] { RunPipeline(o); }, "does not exist");
  o.images_dir = fs::temp_directory_path().string();
  o.cameras_from = "import";
  ExpectErrorContaining([&] { RunPipeline(o); }, "--import");
  o.cameras_from = "colmap";
  o.holdout = 1;
  ExpectErrorContaining([&] { RunPipeline(o); }, "--holdout");
  o.holdout = 0;
  o.reference_mesh = "truth.obj";  // recovered cameras: the frame needs the reference's
  ExpectErrorContaining([&] { RunPipeline(o); }, "--reference-cameras");
  o.reference_mesh = "";
  o.min_expression_gain = 2;
  ExpectErrorContaining([&] { RunPipeline(o); }, "--min-expression-gain must be 0 to 1");
  o.min_expression_gain = 0.12;
  o.expression_change = -1;
  ExpectErrorContaining([&] { RunPipeline(o); }, "--expression-change must be 0 to 1");
  o.expression_change = 0.1;
  o.from_stage = "paint";
  ExpectErrorContaining([&] { RunPipeline(o); }, "Unknown stage");
}

}  // namespace
}  // namespace facemvs
