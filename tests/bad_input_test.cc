// The bad-input corpus: what phones, disks and users hand facemvs. Each case expects one clear
// sentence on stderr, a non-zero exit and nothing half-written in the workspace; the cases a
// tool should simply handle (grayscale, 16-bit, EXIF-rotated, a PNG named .jpg) must succeed.
#include <gtest/gtest.h>
#include <hdf5.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <thread>

#include "cli_util.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/mesh.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/process.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

// A small capture (12 views 400x300, true cameras), made once.
class BadInput : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = Scratch("bad_input");
    fs::create_directories(root_);
    ASSERT_EQ(Facemvs("-q synth --builtin --views 12 --size 400x300 --calibration-views 0 --out " +
                      Quote((root_ / "capture").string())).exit_code, 0);
  }
  static fs::path Capture() { return root_ / "capture"; }
  // A folder of the capture's photos, to spoil.
  fs::path Photos(const std::string& name) {
    const fs::path dir = root_ / name;
    fs::remove_all(dir);
    fs::copy(Capture() / "images", dir);
    return dir;
  }
  static std::string Run(const fs::path& images, const fs::path& ws, const std::string& extra = "") {
    return "-q run " + Quote(images.string()) + " --workspace " + Quote(ws.string()) +
           " --model none " + extra;
  }
  static std::string Import() {
    return "--cameras-from import --import " + Quote((Capture() / "sparse").string());
  }
  // Nothing half-written; when the input was refused up front, nothing but the run record.
  static void ExpectClean(const fs::path& ws, bool refused_up_front) {
    if (!fs::exists(ws)) return;
    for (const auto& e : fs::recursive_directory_iterator(ws)) {
      const std::string name = e.path().filename().string();
      EXPECT_EQ(name.find(".tmp."), std::string::npos) << e.path();
      EXPECT_EQ(name.find(".partial"), std::string::npos) << e.path();
      if (refused_up_front && e.is_regular_file()) {
        EXPECT_TRUE(name == "run.json" || e.path().parent_path().filename() == "logs") << e.path();
      }
    }
  }
  static fs::path root_;
};
fs::path BadInput::root_;

void WritePng(const fs::path& path, const cv::Mat& image) {
  std::vector<uchar> bytes;
  ASSERT_TRUE(cv::imencode(".png", image, bytes));
  WriteFileAtomic(path.string(), std::string(bytes.begin(), bytes.end()));
}

TEST_F(BadInput, EmptyFolder) {
  fs::create_directories(root_ / "empty");
  const fs::path ws = root_ / "ws_empty";
  ExpectOneSentence(Facemvs(Run(root_ / "empty", ws)), "holds 0 images");
  ExpectClean(ws, true);
}

TEST_F(BadInput, FolderOfNonImages) {
  const fs::path dir = root_ / "text";
  fs::create_directories(dir);
  WriteFileAtomic((dir / "notes.txt").string(), "hello");
  WriteFileAtomic((dir / "table.csv").string(), "a,b\n1,2\n");
  const fs::path ws = root_ / "ws_text";
  ExpectOneSentence(Facemvs(Run(dir, ws)), "holds 0 images");
  ExpectClean(ws, true);
}

TEST_F(BadInput, FewerThanThreeImages) {
  const fs::path dir = root_ / "two";
  fs::create_directories(dir);
  fs::copy(Capture() / "images/view_000.png", dir / "a.png");
  fs::copy(Capture() / "images/view_001.png", dir / "b.png");
  const fs::path ws = root_ / "ws_two";
  ExpectOneSentence(Facemvs(Run(dir, ws)), "at least 3");
  ExpectClean(ws, true);
}

TEST_F(BadInput, ZeroByteJpeg) {
  const fs::path dir = Photos("zero");
  WriteFileAtomic((dir / "view_005.png").string(), "");
  const fs::path ws = root_ / "ws_zero";
  ExpectOneSentence(Facemvs(Run(dir, ws, Import())), "view_005.png' is empty");
  ExpectClean(ws, true);
}

TEST_F(BadInput, TruncatedJpeg) {
  const fs::path dir = Photos("truncated");
  fs::remove(dir / "view_004.png");
  const cv::Mat photo = ReadImage((Capture() / "images/view_004.png").string());
  std::vector<uchar> jpg;
  cv::imencode(".jpg", photo, jpg);
  WriteFileAtomic((dir / "view_004.jpg").string(), std::string(jpg.begin(), jpg.begin() + jpg.size() / 2));
  const fs::path ws = root_ / "ws_truncated";
  ExpectOneSentence(Facemvs(Run(dir, ws)), "truncated");
  ExpectClean(ws, true);
}

TEST_F(BadInput, HugeHeaderRefusedBeforeAllocating) {
  const fs::path dir = Photos("huge");
  // A PNG whose header claims 30000x30000 pixels (2.7 GB decoded) over a few bytes of data.
  std::string ihdr;
  for (uint32_t v : {30000u, 30000u}) {
    for (int s = 24; s >= 0; s -= 8) ihdr.push_back(static_cast<char>(v >> s));
  }
  ihdr += std::string("\x08\x02\x00\x00\x00", 5);
  const auto chunk = [](const std::string& type, const std::string& data) {
    std::string c;
    for (int s = 24; s >= 0; s -= 8) c.push_back(static_cast<char>(data.size() >> s));
    return c + type + data + std::string(4, '\0');
  };
  WriteFileAtomic((dir / "view_003.png").string(), std::string("\x89PNG\r\n\x1a\n", 8) +
                                                       chunk("IHDR", ihdr) + chunk("IDAT", "x") +
                                                       chunk("IEND", ""));
  const fs::path ws = root_ / "ws_huge";
  const Result r = Facemvs("-q sfm --images " + Quote(dir.string()) + " --workspace " + Quote(ws.string()));
  ExpectOneSentence(r, "30000x30000");
  ExpectClean(ws, true);
}

TEST_F(BadInput, OnePixelImage) {
  const fs::path dir = Photos("tiny");
  WritePng(dir / "view_002.png", cv::Mat(1, 1, CV_8UC3, cv::Scalar(1, 2, 3)));
  const fs::path ws = root_ / "ws_tiny";
  ExpectOneSentence(Facemvs(Run(dir, ws, Import())), "is 1x1");
  ExpectClean(ws, true);
}

TEST_F(BadInput, MixedSizesWithOneCalibration) {
  const fs::path dir = Photos("mixed");
  cv::Mat small;
  cv::resize(ReadImage((dir / "view_006.png").string()), small, cv::Size(200, 150));
  WritePng(dir / "view_006.png", small);
  const fs::path ws = root_ / "ws_mixed";
  ExpectOneSentence(Facemvs(Run(dir, ws, Import())), "200x150");
  ExpectClean(ws, true);
}

// Handled, not refused: grayscale and 16-bit photos go through the whole reconstruction.
TEST_F(BadInput, GrayAndSixteenBitAreHandled) {
  const fs::path dir = Photos("odd_formats");
  cv::Mat gray, deep;
  cv::cvtColor(ReadImage((dir / "view_000.png").string()), gray, cv::COLOR_BGR2GRAY);
  WritePng(dir / "view_000.png", gray);
  ReadImage((dir / "view_001.png").string()).convertTo(deep, CV_16UC3, 257);
  WritePng(dir / "view_001.png", deep);
  const fs::path ws = root_ / "ws_odd";
  const Result r = Facemvs(Run(dir, ws, Import() + " --to fuse"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(FileExists((ws / "fused.ply").string()));
  // EXIF-rotated photos and PNGs named .jpg: core/image_io (same label).
}

// Without a face the run goes on as for any object. Four photos of noise for views of the
// imported model (its other eight views, without a photo, are left out): depth runs, and
// fusion finds no common surface.
TEST_F(BadInput, NoFaceInAnyImage) {
  const fs::path dir = Photos("noface");
  cv::RNG rng(1);
  int k = 0;
  for (const auto& name : ListDirectory(dir.string())) {
    if (k++ >= 4) {
      fs::remove(dir / name);
      continue;
    }
    cv::Mat noise(300, 400, CV_8UC3);
    rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
    WritePng(dir / name, noise);
  }
  const fs::path ws = root_ / "ws_noface";
  ExpectOneSentence(Facemvs(Run(dir, ws, Import())), "show no common surface");
  ExpectClean(ws, false);
}

// An imported model whose views mostly have no photo: refused before anything runs.
TEST_F(BadInput, ImportWithTooFewPhotos) {
  const fs::path dir = Photos("two_photos");
  int k = 0;
  for (const auto& name : ListDirectory(dir.string())) {
    if (k++ >= 2) fs::remove(dir / name);
  }
  const fs::path ws = root_ / "ws_two_photos";
  ExpectOneSentence(Facemvs(Run(dir, ws, Import())), "only 2 of the model's 12 views have a photo");
  ExpectClean(ws, false);
}

TEST_F(BadInput, ColmapMissingFromPath) {
  const fs::path ws = root_ / "ws_nocolmap";
  const Result r = RunCommand("env PATH=/nonexistent " + Quote(FACEMVS_BINARY) + " " +
                              Run(Capture() / "images", ws));
  ExpectOneSentence(r, "is not on PATH");
  ExpectClean(ws, false);
}

// A batch for a Slurm cluster that is not there: sbatch's failure in one sentence, nothing
// submitted; a rig folder that does not exist; --collect of a folder that holds no batch.
TEST_F(BadInput, BatchWithoutACluster) {
  const fs::path captures = root_ / "batch_captures";
  fs::create_directories(captures);
  fs::copy(Capture(), captures / "one", fs::copy_options::recursive);
  const fs::path out = root_ / "batch_out";
  const std::string batch =
      "-q batch " + Quote(captures.string()) + " --out " + Quote(out.string()) + " --model none ";
  // SLURM_CONF naming no file: refused at once (sbatch itself retries for a minute).
  const Result r = RunCommand("env SLURM_CONF=/nonexistent/slurm.conf " + Quote(FACEMVS_BINARY) +
                              " " + batch + "--scheduler slurm --no-wait");
  const bool sbatch = !FindOnPath("sbatch").empty();
  ExpectOneSentence(r, sbatch ? "/nonexistent/slurm.conf" : "is not on PATH");
  EXPECT_FALSE(fs::exists(out / "batch.json"));  // nothing submitted, no batch to collect
  // A slurm.conf sbatch cannot use: its failure, in one sentence.
  const fs::path empty_conf = root_ / "empty_slurm.conf";
  WriteFileAtomic(empty_conf.string(), "");
  const Result broken =
      RunCommand("env SLURM_CONF=" + Quote(empty_conf.string()) + " " + Quote(FACEMVS_BINARY) +
                 " " + batch + "--scheduler slurm --no-wait");
  ExpectOneSentence(broken, sbatch ? "sinfo" : "is not on PATH");
  EXPECT_FALSE(fs::exists(out / "batch.json"));
  ExpectOneSentence(Facemvs(batch + "--cameras-from " + Quote((root_ / "no_rig").string())),
                    "no_rig");
  ExpectOneSentence(Facemvs("-q batch --collect " + Quote((root_ / "no_batch").string())),
                    "holds no batch");
}

TEST_F(BadInput, ColmapRegistersNothing) {
  // Five small photos of noise: SIFT finds many features, none of which match.
  const fs::path dir = root_ / "unmatchable";
  fs::remove_all(dir);
  fs::create_directories(dir);
  cv::RNG rng(2);
  for (int k = 0; k < 5; ++k) {
    cv::Mat noise(150, 200, CV_8UC3);
    rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
    WritePng(dir / ("noise_" + std::to_string(k) + ".png"), noise);
  }
  const fs::path ws = root_ / "ws_unmatchable";
  const Result r =
      Facemvs("-q sfm --images " + Quote(dir.string()) + " --workspace " + Quote(ws.string()));
  ExpectOneSentence(r, "registered");
  // COLMAP's reason and the face-aware recovery's, joined under one stage name (in the
  // warning too).
  EXPECT_NE(r.err.find("nor could the face-aware recovery: a face was found in 0 of 5"),
            std::string::npos)
      << r.err;
  std::istringstream lines(r.err);
  for (std::string line; std::getline(lines, line);) {
    EXPECT_EQ(line.find("sfm: "), line.rfind("sfm: ")) << line;
    EXPECT_EQ(line.find(".)"), std::string::npos) << line;
  }
  ExpectClean(ws, false);
}

TEST_F(BadInput, MalformedCamerasTxtNamesTheLine) {
  const fs::path model = root_ / "bad_cameras";
  fs::remove_all(model);
  fs::copy(Capture() / "sparse", model);
  std::ofstream(model / "cameras.txt", std::ios::app) << "2 PINHOLE 400 three 400 200 150\n";
  const fs::path ws = root_ / "ws_bad_cameras";
  ExpectOneSentence(Facemvs("-q import --workspace " + Quote(ws.string()) + " --colmap " + Quote(model.string())),
                    "line");
  ExpectClean(ws, true);
}

TEST_F(BadInput, MalformedImagesTxtNamesTheLine) {
  const fs::path model = root_ / "bad_images";
  fs::remove_all(model);
  fs::copy(Capture() / "sparse", model);
  std::ofstream(model / "images.txt", std::ios::app) << "99 1 0 0 0 0 0 nan 1 extra.png\n\n";
  const fs::path ws = root_ / "ws_bad_images";
  ExpectOneSentence(Facemvs("-q import --workspace " + Quote(ws.string()) + " --colmap " + Quote(model.string())),
                    "line");
  ExpectClean(ws, true);
}

TEST_F(BadInput, TransformsJsonMissingKeysOrNaN) {
  const fs::path ws = root_ / "ws_transforms";
  const fs::path missing = root_ / "missing.json", nan = root_ / "nan.json";
  WriteFileAtomic(missing.string(), R"({"frames": [{"file_path": "images/a.png"}]})");
  WriteFileAtomic(nan.string(), R"({"fl_x": NaN, "fl_y": 1, "cx": 1, "cy": 1, "w": 4, "h": 4, "frames": []})");
  ExpectOneSentence(Facemvs("-q import --workspace " + Quote(ws.string()) + " --transforms " + Quote(missing.string())),
                    "missing.json");
  ExpectOneSentence(Facemvs("-q import --workspace " + Quote(ws.string()) + " --transforms " + Quote(nan.string())),
                    "nan.json");
  ExpectClean(ws, true);
}

// A fused cloud's layout (binary, with normals and colours), as the writer makes it; a run to
// fuse for a real one cost 40 s of CI and reads no differently.
TEST_F(BadInput, PlyWithTruncatedBody) {
  const fs::path ws = root_ / "ws_ply";
  fs::create_directories(ws);
  TriangleMesh cloud;
  cv::RNG rng(2);
  for (int i = 0; i < 5000; ++i) {
    const Eigen::Vector3f n =
        Eigen::Vector3f(rng.gaussian(1), rng.gaussian(1), rng.gaussian(1)).normalized();
    cloud.vertices.push_back(0.1f * n);
    cloud.normals.push_back(n);
    cloud.colors.push_back(Eigen::Vector3f(rng.uniform(0.f, 1.f), 0.5f, 0.5f));
  }
  WritePlyFile(cloud, (ws / "fused.ply").string());
  const std::string ply = ReadFileToString((ws / "fused.ply").string());
  WriteFileAtomic((root_ / "cut.ply").string(), ply.substr(0, ply.size() * 2 / 3));
  ExpectOneSentence(Facemvs("-q mesh --workspace " + Quote(ws.string()) + " --input " +
                            Quote((root_ / "cut.ply").string())),
                    "cut.ply");
  EXPECT_FALSE(fs::exists(ws / "mesh/mesh.ply"));
  ExpectClean(ws, false);
}

TEST_F(BadInput, ObjWithOutOfRangeIndices) {
  WriteFileAtomic((root_ / "bad.obj").string(), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n");
  const fs::path out = root_ / "renders_bad_obj";
  ExpectOneSentence(Facemvs("-q render --mesh " + Quote((root_ / "bad.obj").string()) + " --sparse " +
                            Quote((Capture() / "sparse").string()) + " --out " + Quote(out.string())),
                    "bad.obj");
  EXPECT_FALSE(fs::exists(out / "view_000.png"));
}

TEST_F(BadInput, Hdf5ModelMissingADataset) {
  const fs::path ws = root_ / "ws_h5";
  ASSERT_EQ(Facemvs(Run(Capture() / "images", ws, Import() + " --to landmarks")).exit_code, 0);
  // A real HDF5 file holding only the mean shape: every other dataset of the layout is missing.
  const std::string partial = (root_ / "partial.h5").string();
  const hid_t file = H5Fcreate(partial.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  ASSERT_GE(file, 0);
  const hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
  H5Pset_create_intermediate_group(lcpl, 1);
  const hsize_t n = 9;
  const hid_t space = H5Screate_simple(1, &n, nullptr);
  const hid_t set = H5Dcreate2(file, "/shape/model/mean", H5T_NATIVE_FLOAT, space, lcpl, H5P_DEFAULT, H5P_DEFAULT);
  const float mean[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  H5Dwrite(set, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, mean);
  H5Dclose(set), H5Sclose(space), H5Pclose(lcpl), H5Fclose(file);
  ExpectOneSentence(Facemvs("-q fit --workspace " + Quote(ws.string()) + " --model " + Quote(partial)),
                    "has no dataset");
  // The HDF5 signature and nothing else: not an HDF5 file at all.
  const std::string broken = (root_ / "broken.h5").string();
  WriteFileAtomic(broken, std::string("\x89HDF\r\n\x1a\n", 8) + std::string(200, '\0'));
  ExpectOneSentence(Facemvs("-q fit --workspace " + Quote(ws.string()) + " --model " + Quote(broken)), "broken.h5");
  EXPECT_FALSE(fs::exists(ws / "fit/fit.json"));
  ExpectClean(ws, false);
}

TEST_F(BadInput, NonWritableWorkspace) {
  // /proc refuses new files even to root (chmod would not stop a root CI).
  ExpectOneSentence(Facemvs(Run(Capture() / "images", "/proc/facemvs_ws", Import())), "/proc/facemvs_ws");
  // A workspace whose parent is a file.
  WriteFileAtomic((root_ / "a_file").string(), "x");
  ExpectOneSentence(Facemvs(Run(Capture() / "images", root_ / "a_file/ws", Import())), "a_file");
}

TEST_F(BadInput, FullDisk) {
  // RLIMIT_FSIZE makes writes past 200 KB fail (EFBIG) as a full disk would; SIGXFSZ ignored.
  const fs::path ws = root_ / "ws_full";
  const Result r = RunCommand("bash -c " + Quote("ulimit -f 200; trap '' XFSZ; exec " +
                                                 Quote(FACEMVS_BINARY) + " " +
                                                 Run(Capture() / "images", ws, Import())));
  ExpectOneSentence(r, "disk full");
  ExpectClean(ws, false);
}

TEST_F(BadInput, PathsWithSpacesAndNonAscii) {
  const fs::path dir = Photos("photos with spaces — é ü 顔");
  const fs::path ws = root_ / "workspace with spaces — ü";
  const Result r = Facemvs(Run(dir, ws, Import() + " --to fuse"));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(FileExists((ws / "fused.ply").string()));
}

TEST_F(BadInput, UnknownOptionAndBadValues) {
  EXPECT_EQ(Facemvs("run --no-such-option x").exit_code, 2);
  ExpectOneSentence(Facemvs(Run(Capture() / "images", root_ / "ws_holdout", Import() + " --holdout 1")), "holdout");
  ExpectOneSentence(Facemvs("-q texture --workspace " + Quote((root_ / "nothing").string())), "mesh.ply");
}

// The suite's capture: 24 depth maps of about half a second each, so the interrupt lands
// inside depth.
TEST_F(BadInput, CtrlCDuringDepth) {
  const fs::path ws = root_ / "ws_interrupted";
  const std::string args = "run " + Quote((Capture() / "images").string()) + " --workspace " +
                           Quote(ws.string()) + " --model none " + Import();
  const std::string err = (root_ / "interrupted.err").string(), pid = (root_ / "interrupted.pid").string();
  std::system(("(" + Quote(FACEMVS_BINARY) + " " + args + " > /dev/null 2> " + Quote(err) + " & echo $! > " +
               Quote(pid) + "; wait) &").c_str());
  // Interrupt once the first depth map exists.
  bool depth_started = false;
  for (int i = 0; i < 600 && !depth_started; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    depth_started = fs::exists(ws / "dense/stereo/depth_maps") && !fs::is_empty(ws / "dense/stereo/depth_maps");
  }
  ASSERT_TRUE(depth_started);
  std::system(("kill -INT $(cat " + Quote(pid) + ")").c_str());
  for (int i = 0; i < 100 && RunCommand("kill -0 $(cat " + Quote(pid) + ")").exit_code == 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  Result interrupted;
  interrupted.exit_code = 130;
  interrupted.err = ReadFileToString(err);
  // The last line is the interrupt's sentence (progress lines precede it).
  const std::string last = interrupted.err.substr(interrupted.err.rfind("facemvs:"));
  EXPECT_NE(last.find("interrupted"), std::string::npos) << interrupted.err;
  ExpectClean(ws, false);
  const Result resumed = Facemvs("-q " + args);
  EXPECT_EQ(resumed.exit_code, 0) << resumed.err;
  EXPECT_TRUE(FileExists((ws / "texture/face.glb").string()));
}

}  // namespace
}  // namespace facemvs
