// The facemvs binary as a user meets it: help, bad input, and a real COLMAP reading our model.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "facemvs/core/file_util.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/sparse_model.h"
#include "cli_util.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

void ExpectNothingWritten(const fs::path& out) {
  EXPECT_FALSE(fs::exists(out)) << out;
  if (fs::exists(out.parent_path())) {
    for (const auto& e : fs::directory_iterator(out.parent_path())) {
      EXPECT_EQ(e.path().filename().string().find(out.filename().string() + ".partial"),
                std::string::npos)
          << e.path();
    }
  }
}

TEST(Cli, HelpListsEveryCommand) {
  const Result help = Facemvs("--help");
  EXPECT_EQ(help.exit_code, 0);
  for (const char* c : {"calibrate", "sfm", "import", "export", "landmarks", "mask", "depth",
                        "fuse", "fit", "mesh", "texture", "render", "eval", "run", "synth",
                        "demo", "batch"}) {
    EXPECT_NE(help.out.find(std::string("  ") + c + " "), std::string::npos) << c;
  }
  EXPECT_EQ(help.out.find("not built"), std::string::npos) << "every command is built";
  const Result texture = Facemvs("texture --workspace /nonexistent/ws");
  EXPECT_EQ(texture.exit_code, 1);
  ExpectOneSentence(texture, "mesh.ply");
  EXPECT_EQ(Facemvs("synth --help").exit_code, 0);
  const Result bad = Facemvs("synth --no-such-option 3");
  EXPECT_EQ(bad.exit_code, 2);
  // `run --help` lists the stages from the pipeline's table, in order.
  const Result run = Facemvs("run --help");
  EXPECT_EQ(run.exit_code, 0);
  size_t at = 0;
  for (const char* stage : {"calibrate", "cameras", "landmarks", "mask", "holdout", "depth", "fuse",
                            "fit", "mesh", "texture", "render", "eval", "report"}) {
    const size_t found = run.out.find(std::string("\n  ") + stage + " ", at);
    EXPECT_NE(found, std::string::npos) << stage << " is not listed in order";
    if (found != std::string::npos) at = found;
  }
  // The shipped face model is the default; --no-model and --model exclude each other.
  EXPECT_NE(run.out.find("ict_face_light.h5"), std::string::npos);
  EXPECT_NE(Facemvs("run x --workspace y --model m.h5 --no-model").exit_code, 0);
}

// `run` killed with SIGKILL at several moments, rerun each time: it always finishes, and its
// figures equal an uninterrupted run's.
TEST(Cli, RunKilledAndResumed) {
  const fs::path dir = Scratch("kill");
  const std::string capture = (dir / "capture").string();
  ASSERT_EQ(Facemvs("synth --builtin --views 12 --size 400x300 --calibration-views 0 --out " +
                    Quote(capture)).exit_code, 0);
  const auto run = [&](const fs::path& ws) {
    return "run " + Quote(capture + "/images") + " --workspace " + Quote(ws.string()) +
           " --cameras-from import --import " + Quote(capture + "/sparse") +
           " --holdout 4 --model none --reference " + Quote(capture + "/truth/mesh.obj");
  };
  const auto start = std::chrono::steady_clock::now();
  ASSERT_EQ(Facemvs(run(dir / "clean")).exit_code, 0);
  const double duration = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const auto figures = [](const fs::path& ws) {
    const auto r = nlohmann::json::parse(ReadFileToString((ws / "eval/report.json").string()));
    return std::make_pair(r["images"]["psnr_mean"].get<double>(),
                          r["geometry"]["accuracy_median_mm"].get<double>());
  };
  const auto clean = figures(dir / "clean");
  // run.json: each stage once (the mesh stage runs in a process of its own), with a peak memory.
  const nlohmann::json record =
      nlohmann::json::parse(ReadFileToString((dir / "clean/run.json").string()));
  std::map<std::string, int> recorded;
  for (const auto& stage : record["stages"]) {
    ++recorded[stage["name"].get<std::string>()];
    EXPECT_GT(stage["peak_memory_mib"].get<double>(), 1.0) << stage["name"];
  }
  for (const char* stage : {"cameras", "depth", "fuse", "mesh", "texture", "render", "eval"}) {
    EXPECT_EQ(recorded[stage], 1) << stage;
  }
  // A much longer path than the clean run's: the mesh must not depend on it.
  const fs::path ws = dir / "killed at six moments and resumed each time, ä longer path";
  // Six moments drawn over the uninterrupted run's duration, new ones in every run, so that
  // runs add up to cover it (the seed is printed, so a failure can be replayed). Ten took 60 s
  // more of CI's time.
  const unsigned seed = std::random_device()();
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> moment(0.1, std::max(0.5, duration));
  std::printf("kill moments (seed %u, clean run %.1f s):", seed, duration);
  for (int k = 0; k < 6; ++k) {
    const double after = moment(rng);
    std::printf(" %.2f", after);
    RunCommand("timeout -s KILL " + std::to_string(after) + " " + Quote(FACEMVS_BINARY) + " " +
               run(ws));
  }
  std::printf("\n");
  const Result final_run = Facemvs(run(ws));
  ASSERT_EQ(final_run.exit_code, 0) << final_run.err;
  const auto resumed = figures(ws);
  EXPECT_DOUBLE_EQ(resumed.first, clean.first);
  EXPECT_DOUBLE_EQ(resumed.second, clean.second);
  for (const char* file : {"fused.ply", "mesh/mesh.ply"}) {
    EXPECT_EQ(ReadFileToString((ws / file).string()), ReadFileToString((dir / "clean" / file).string()))
        << file << " differs";
  }
  // Nothing half-written is left behind.
  for (const auto& e : fs::recursive_directory_iterator(ws)) {
    EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << e.path();
  }
}

// One thread or two: the same bytes (depth sums per pixel in a fixed order, fusion and
// texture charts merged in a fixed order, the mesh in a fresh process).
TEST(Cli, RunIsDeterministicAcrossThreadCounts) {
  const fs::path dir = Scratch("threads");
  const std::string capture = (dir / "capture").string();
  ASSERT_EQ(Facemvs("-q synth --builtin --views 12 --size 400x300 --calibration-views 0 --out " +
                    Quote(capture)).exit_code, 0);
  for (const char* threads : {"1", "2"}) {
    const Result r = RunCommand(std::string("OMP_NUM_THREADS=") + threads + " " + Quote(FACEMVS_BINARY) +
                                " -q run " + Quote(capture + "/images") + " --workspace " +
                                Quote((dir / threads).string()) + " --cameras-from import --import " +
                                Quote(capture + "/sparse") + " --holdout 4 --model none");
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  for (const char* file : {"fused.ply", "mesh/mesh.ply", "texture/face.png", "texture/face.obj",
                           "texture/face.glb"}) {
    EXPECT_EQ(ReadFileToString((dir / "1" / file).string()), ReadFileToString((dir / "2" / file).string()))
        << file << " differs between 1 and 2 threads";
  }
}

TEST(Cli, FitBadInput) {
  const fs::path ws = Scratch("fit_ws");
  fs::create_directories(ws);
  const std::string model = std::string(FACEMVS_MODEL_FILE);
  const fs::path garbage = ws / "garbage.h5";
  std::ofstream(garbage.string()) << "not an HDF5 file\n";
  const std::string w = " --workspace " + Quote(ws.string());
  ExpectOneSentence(Facemvs("fit" + w + " --model " + Quote((ws / "missing.h5").string())),
                    "does not exist");
  ExpectOneSentence(Facemvs("fit" + w + " --model " + Quote(garbage.string())), "garbage.h5");
  // Without --model the shipped model is found: what is missing is the landmarks.
  ExpectOneSentence(RunCommand("env -u FACEMVS_MODEL " + Quote(FACEMVS_BINARY) + " fit" + w),
                    "landmarks3d.txt");
  if (fs::exists(model)) {
    ExpectOneSentence(Facemvs("fit" + w + " --model " + Quote(model)), "landmarks3d.txt");
    // Too few landmarks, and an id out of range.
    std::ofstream((ws / "landmarks3d.txt").string()) << "30 0 0 0.5 2 0.1\n31 0.01 0 0.5 2 0.1\n";
    ExpectOneSentence(Facemvs("fit" + w + " --model " + Quote(model)), "at least 6");
    std::ofstream((ws / "landmarks3d.txt").string()) << "99 0 0 0.5 2 0.1\n";
    ExpectOneSentence(Facemvs("fit" + w + " --model " + Quote(model)), "line 1");
    ExpectOneSentence(Facemvs("fit" + w + " --model " + Quote(model) + " --scale-from camera"),
                      "--scale-from");
  }
  EXPECT_FALSE(fs::exists(ws / "fit" / "fit.json"));
}

TEST(Cli, SynthBadInput) {
  const fs::path dir = Scratch("inputs");
  fs::create_directories(dir);
  TriangleMesh plain;
  plain.vertices = {{0, 0, 0}, {0.1f, 0, 0}, {0, 0.1f, 0}};
  plain.faces = {{0, 1, 2}};
  WriteObjFile(plain, (dir / "plain.obj").string());
  std::ofstream((dir / "no_texture.obj").string())
      << "mtllib no_texture.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n";
  std::ofstream((dir / "no_texture.mtl").string()) << "newmtl m\nmap_Kd missing.png\n";
  std::ofstream((dir / "bad_index.obj").string()) << "v 0 0 0\nv 1 0 0\nf 1 2 9\n";
  const fs::path out = Scratch("out");
  const std::string o = " --out " + Quote(out.string());

  struct Case {
    std::string args, needle;
  };
  const std::vector<Case> cases = {
      {"synth --mesh /nonexistent/head.obj" + o, "/nonexistent/head.obj"},
      {"synth --mesh " + Quote((dir / "plain.obj").string()) + o, "neither a texture"},
      {"synth --mesh " + Quote((dir / "no_texture.obj").string()) + o, "missing.png"},
      {"synth --mesh " + Quote((dir / "bad_index.obj").string()) + o, "line 3"},
      {"synth --builtin --size 0x0" + o, "--size"},
      {"synth --builtin --size 800by600" + o, "--size"},
      {"synth --builtin --views 0" + o, "--views"},
      {"synth --builtin --background neon" + o, "--background"},
      {"synth" + o, "exactly one of"},
      {"synth --model /nonexistent/model.h5" + o, "does not exist"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.args);
    const Result r = Facemvs(c.args);
    EXPECT_EQ(r.exit_code, 1);
    ExpectOneSentence(r, c.needle);
    ExpectNothingWritten(out);
  }
  // Unwritable output locations (root may write anywhere else, so use /proc and a file).
  for (const std::string& target : {std::string("/proc/facemvs_out"),
                                    (dir / "plain.obj" / "out").string()}) {
    SCOPED_TRACE(target);
    const Result r = Facemvs("synth --builtin --views 3 --size 64x48 --out " + Quote(target));
    EXPECT_EQ(r.exit_code, 1);
    ExpectOneSentence(r, "");
  }
  // An existing folder that is not a capture is never replaced.
  const fs::path precious = Scratch("precious");
  fs::create_directories(precious);
  std::ofstream((precious / "keep.txt").string()) << "user data";
  const Result r = Facemvs("synth --builtin --views 3 --size 64x48 --out " + Quote(precious.string()));
  ExpectOneSentence(r, "not empty");
  EXPECT_TRUE(fs::exists(precious / "keep.txt"));
}

TEST(Cli, SynthIntoPathWithSpacesAndNonAscii) {
  const fs::path out = Scratch("capture with spaces é");
  const Result r = Facemvs("-q synth --builtin --views 3 --size 96x72 --calibration-views 0 --out " +
                           Quote(out.string()));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(fs::exists(out / "images" / "view_002.png"));
  EXPECT_TRUE(fs::exists(out / "run.json"));
  const nlohmann::json run = nlohmann::json::parse(ReadFileToString((out / "run.json").string()));
  EXPECT_EQ(run["stages"][0]["name"], "synth");
  EXPECT_GT(run["stages"][0]["peak_memory_mib"].get<double>(), 1.0);
  EXPECT_TRUE(run["versions"].contains("opencv"));
}

TEST(Cli, RenderAndEvalBadInput) {
  const fs::path out = Scratch("render_out");
  ExpectOneSentence(Facemvs("render --mesh /nonexistent.obj --workspace /nonexistent --out " +
                            Quote(out.string())),
                    "cameras.txt");
  ExpectOneSentence(Facemvs("render --mesh x.obj --workspace /tmp --renderer vulkan --out " +
                            Quote(out.string())),
                    "embree or osmesa");
  ExpectOneSentence(Facemvs("eval --photos /nonexistent --renders /nonexistent --out " +
                            Quote((out / "r.json").string())),
                    "does not exist");
  ExpectOneSentence(Facemvs("eval --reference /nonexistent.obj --out " +
                            Quote((out / "r.json").string())),
                    "--target");
}

TEST(Cli, CalibrateWritesCameraJson) {
  const std::string photos = std::string(FACEMVS_SHARED_DIR) + "/calibration/opencv_left";
  if (!fs::exists(photos)) GTEST_SKIP() << "shared chessboard photos not found at " << photos;
  const fs::path out = Scratch("calib") / "camera.json";
  const Result r = Facemvs("-q calibrate --images " + Quote(photos) +
                           " --board 9x6 --square 0.025 --model opencv --fix-aspect --out " +
                           Quote(out.string()));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("left02.jpg"), std::string::npos);
  EXPECT_NE(r.out.find("RMS"), std::string::npos);
  const nlohmann::json j = nlohmann::json::parse(ReadFileToString(out.string()));
  EXPECT_EQ(j["model"], "FULL_OPENCV");
  EXPECT_EQ(j["width"], 640);
  EXPECT_LT(j["rms_px"].get<double>(), 0.45);
  EXPECT_GE(j["images_used"].size(), 10u);
  ExpectOneSentence(Facemvs("calibrate --images " + Quote(photos) + " --board 9x9 --out " +
                            Quote(out.string())),
                    "square board");
  ExpectOneSentence(Facemvs("calibrate --images /nonexistent --out " + Quote(out.string())),
                    "does not exist");
}

TEST(Cli, SfmAndImportBadInput) {
  const fs::path capture = Scratch("sfm_bad_capture");
  ASSERT_EQ(Facemvs("-q synth --builtin --views 3 --size 160x120 --calibration-views 0 --out " +
                    Quote(capture.string()))
                .exit_code,
            0);
  const fs::path two = Scratch("two_images");
  fs::create_directories(two);
  fs::copy_file(capture / "images/view_000.png", two / "a.png");
  fs::copy_file(capture / "images/view_001.png", two / "b.png");
  const std::string ws = " --workspace " + Quote(Scratch("sfm_ws").string());
  ExpectOneSentence(Facemvs("sfm --images " + Quote(two.string()) + ws), "at least 3");
  ExpectOneSentence(RunCommand("env PATH=/nonexistent " + Quote(FACEMVS_BINARY) + " sfm --images " +
                               Quote((capture / "images").string()) + ws),
                    "not on PATH");
  ExpectOneSentence(Facemvs("sfm --images " + Quote((capture / "images").string()) +
                            " --matcher spatial" + ws),
                    "--matcher");

  const fs::path bad = Scratch("bad_models");
  fs::create_directories(bad / "model");
  std::ofstream((bad / "model/cameras.txt").string()) << "1 PINHOLE 800 600 500 500 400 300\n";
  std::ofstream((bad / "model/images.txt").string())
      << "# header\n1 1 0 0 0 0 0 0 1 a.png\n\n2 1 0 0 zero 0 0 0 1 b.png\n\n";
  ExpectOneSentence(Facemvs("import --colmap " + Quote((bad / "model").string()) + ws),
                    "images.txt line 4");
  std::ofstream((bad / "missing.json").string())
      << R"({"fl_x": 500, "cx": 320, "cy": 240, "w": 640, "h": 480, "frames": [{"file_path": "a.png", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,1],[0,0,0,1]]}]})";
  ExpectOneSentence(Facemvs("import --transforms " + Quote((bad / "missing.json").string()) + ws),
                    "fl_y");
  std::ofstream((bad / "nan.json").string())
      << R"({"fl_x": NaN, "fl_y": 500, "cx": 320, "cy": 240, "w": 640, "h": 480, "frames": []})";
  ExpectOneSentence(Facemvs("import --transforms " + Quote((bad / "nan.json").string()) + ws),
                    "not valid JSON");
  ExpectOneSentence(Facemvs("import --colmap a --transforms b" + ws), "exactly one");
}

TEST(Cli, ExportImportRoundTrip) {
  const fs::path capture = Scratch("export_capture");
  ASSERT_EQ(Facemvs("-q synth --builtin --views 4 --size 160x120 --k1 -0.05 --calibration-views 0 "
                    "--out " + Quote(capture.string()))
                .exit_code,
            0);
  const fs::path t = Scratch("export_t") / "transforms.json";
  ASSERT_EQ(Facemvs("-q export --workspace " + Quote(capture.string()) + " --transforms " +
                    Quote(t.string()))
                .exit_code,
            0);
  const fs::path ws = Scratch("import_ws");
  ASSERT_EQ(Facemvs("-q import --workspace " + Quote(ws.string()) + " --transforms " +
                    Quote(t.string()) + " --images " + Quote((capture / "images").string()))
                .exit_code,
            0);
  EXPECT_TRUE(fs::exists(ws / "images/view_003.png"));
  const SparseModel a = ReadSparseModelText((capture / "sparse").string());
  const SparseModel b = ReadSparseModelText((ws / "sparse").string());
  ASSERT_EQ(a.images.size(), b.images.size());
  for (const auto& [id, image] : a.images) {
    EXPECT_LT((b.images.at(id).ProjectionCenter() - image.ProjectionCenter()).norm(), 1e-9);
  }
}

// A real COLMAP reads our text model: model_converter to binary and back gives our cameras.
TEST(Cli, ColmapReadsOurModel) {
  if (RunCommand("command -v colmap").exit_code != 0) {
    FAIL() << "colmap is not on PATH; scripts/setup.sh installs it (Debian package colmap).";
  }
  const fs::path capture = Scratch("colmap_capture");
  ASSERT_EQ(Facemvs("-q synth --builtin --views 4 --size 160x120 --k1 -0.1 --k2 0.01 "
                    "--calibration-views 0 --out " + Quote(capture.string()))
                .exit_code,
            0);
  const fs::path bin = Scratch("colmap_bin"), txt = Scratch("colmap_txt");
  fs::create_directories(bin);
  fs::create_directories(txt);
  const std::string env = "QT_QPA_PLATFORM=offscreen ";
  const Result to_bin = RunCommand(env + "colmap model_converter --input_path " +
                                   Quote((capture / "sparse").string()) + " --output_path " +
                                   Quote(bin.string()) + " --output_type BIN");
  ASSERT_EQ(to_bin.exit_code, 0) << to_bin.err;
  EXPECT_TRUE(fs::exists(bin / "cameras.bin"));
  const Result to_txt = RunCommand(env + "colmap model_converter --input_path " +
                                   Quote(bin.string()) + " --output_path " + Quote(txt.string()) +
                                   " --output_type TXT");
  ASSERT_EQ(to_txt.exit_code, 0) << to_txt.err;
  const SparseModel ours = ReadSparseModelText((capture / "sparse").string());
  const SparseModel back = ReadSparseModelText(txt.string());
  ASSERT_EQ(back.cameras.size(), ours.cameras.size());
  for (const auto& [id, c] : ours.cameras) {
    const Camera& b = back.cameras.at(id);
    EXPECT_EQ(b.model, c.model);
    EXPECT_EQ(b.width, c.width);
    ASSERT_EQ(b.params.size(), c.params.size());
    for (size_t i = 0; i < c.params.size(); ++i) {
      EXPECT_NEAR(b.params[i], c.params[i], 1e-9 * std::max(1.0, std::abs(c.params[i])));
    }
  }
  ASSERT_EQ(back.images.size(), ours.images.size());
  for (const auto& [id, im] : ours.images) {
    const Image& b = back.images.at(id);
    EXPECT_EQ(b.name, im.name);
    EXPECT_LT(b.cam_from_world.rotation.angularDistance(im.cam_from_world.rotation), 1e-9);
    EXPECT_LT((b.cam_from_world.translation - im.cam_from_world.translation).norm(), 1e-9);
  }
}

}  // namespace
}  // namespace facemvs
