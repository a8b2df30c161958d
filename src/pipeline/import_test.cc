#include <gtest/gtest.h>

#include <filesystem>

#include "expect_error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/pipeline/commands.h"
#include "facemvs/sfm/sfm.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

// A 400x300 capture with a distorted lens, and its true model with sparse points observed by
// every view (synth writes none).
fs::path Capture() {
  const fs::path dir = fs::temp_directory_path() / "import_capture";
  fs::remove_all(dir);
  SynthOptions s;
  s.out_dir = dir.string();
  s.views = 4;
  s.width = 400;
  s.height = 300;
  s.k1 = -0.08;
  s.calibration_views = 0;
  RunSynth(s, MakeBuiltinSubject());
  SparseModel model = ReadSparseModelText((dir / "sparse").string());
  for (int k = 0; k < 27; ++k) {
    Point3D point;
    point.point3D_id = k + 1;
    point.xyz = 0.03 * Eigen::Vector3d(k % 3 - 1, (k / 3) % 3 - 1, k / 9 - 1);
    for (auto& [id, image] : model.images) {
      Point2D p;
      p.xy = model.CameraOf(image).Project(image.cam_from_world * point.xyz);
      p.point3D_id = point.point3D_id;
      point.track.push_back({id, static_cast<int>(image.points2D.size())});
      image.points2D.push_back(p);
    }
    model.points3D[point.point3D_id] = point;
  }
  WriteSparseModelText(model, (dir / "model").string());
  return dir;
}

// Imports the capture's model and photos into a new workspace WS.
ImportOptions OptionsFor(const fs::path& capture, const fs::path& ws) {
  fs::remove_all(ws);
  ImportOptions o;
  o.workspace = ws.string();
  o.colmap_dir = (capture / "model").string();
  o.images_dir = (capture / "images").string();
  return o;
}

// Photos larger than --max-image-size are copied resized; each camera and its 2D points are
// scaled so that the true 3D points still project onto their observations.
TEST(Import, ResizesPhotosWithTheirCameras) {
  const fs::path capture = Capture();
  const fs::path ws = fs::temp_directory_path() / "import_resized";
  ImportOptions o = OptionsFor(capture, ws);
  o.max_image_size = 200;
  ASSERT_EQ(RunImport(o), 4);
  const SparseModel full = ReadSparseModelText((capture / "model").string());
  const SparseModel small = ReadSparseModelText((ws / "sparse").string());
  ASSERT_FALSE(small.points3D.empty());
  for (const auto& [id, image] : small.images) {
    const Camera& camera = small.CameraOf(image);
    EXPECT_EQ(camera.width, 200);
    EXPECT_EQ(camera.height, 150);
    EXPECT_NEAR(camera.GetIntrinsics().k1, -0.08, 1e-12);  // distortion is in normalized units
    const cv::Mat photo = ReadImage((ws / "images" / image.name).string());
    EXPECT_EQ(photo.cols, 200);
    EXPECT_EQ(photo.rows, 150);
    const Image& original = full.images.at(id);
    ASSERT_EQ(image.points2D.size(), original.points2D.size());
    int checked = 0;
    for (size_t k = 0; k < image.points2D.size(); ++k) {
      const Point2D& p = image.points2D[k];
      EXPECT_NEAR((p.xy - 0.5 * original.points2D[k].xy).norm(), 0, 1e-9);
      if (p.point3D_id < 0) continue;
      const Eigen::Vector3d in_cam = image.cam_from_world * small.points3D.at(p.point3D_id).xyz;
      EXPECT_LT((camera.Project(in_cam) - p.xy).norm(), 1e-6);
      ++checked;
    }
    EXPECT_GT(checked, 0) << image.name;
  }
  // The sizes the photos have: nothing changes.
  o.workspace = (ws / "kept").string();
  o.max_image_size = 400;
  RunImport(o);
  const SparseModel kept = ReadSparseModelText((ws / "kept/sparse").string());
  EXPECT_EQ(kept.cameras.begin()->second.params, full.cameras.begin()->second.params);
  EXPECT_EQ(ReadImage((ws / "kept/images/view_000.png").string()).cols, 400);
}

TEST(Import, RefusesToResizeThePhotosInPlace) {
  const fs::path capture = Capture();
  const fs::path ws = fs::temp_directory_path() / "import_in_place";
  ImportOptions o = OptionsFor(capture, ws);
  RunImport(o);
  o.images_dir = (ws / "images").string();
  o.max_image_size = 200;
  ExpectErrorContaining([&] { RunImport(o); }, "resized in place");
  EXPECT_EQ(ReadImage((ws / "images/view_000.png").string()).cols, 400);
  o.max_image_size = 10;
  ExpectErrorContaining([&] { RunImport(o); }, "at least 64");
}

// A photo taken twice (WS/duplicates.json, as sfm writes it) leaves `export` with its twin's
// camera; an import's cameras replace that list, and a list that is not one is refused.
TEST(Export, DuplicatesTakeTheirTwinsCameras) {
  const fs::path capture = Capture();
  const fs::path ws = fs::temp_directory_path() / "export_duplicates";
  RunImport(OptionsFor(capture, ws));
  WriteDuplicates({{"view_001_again.png", "view_001.png"}, {"lost.png", "not_there.png"}},
                  ws.string());
  ExportOptions e;
  e.workspace = ws.string();
  e.colmap_dir = (ws / "out").string();
  ASSERT_EQ(RunExport(e), 5);  // the four, and the copy whose twin has a camera
  const SparseModel out = ReadSparseModelText(e.colmap_dir);
  std::map<std::string, Image> by_name;
  for (const auto& [id, image] : out.images) by_name[image.name] = image;
  ASSERT_TRUE(by_name.count("view_001_again.png"));
  EXPECT_FALSE(by_name.count("lost.png"));
  const Image& copy = by_name.at("view_001_again.png");
  const Image& twin = by_name.at("view_001.png");
  EXPECT_EQ(copy.camera_id, twin.camera_id);
  EXPECT_TRUE(copy.cam_from_world.rotation.isApprox(twin.cam_from_world.rotation));
  EXPECT_TRUE(copy.cam_from_world.translation.isApprox(twin.cam_from_world.translation));
  EXPECT_NE(copy.image_id, twin.image_id);
  EXPECT_TRUE(copy.points2D.empty());
  RunImport(OptionsFor(capture, ws));
  EXPECT_TRUE(ReadDuplicates(ws.string()).empty());
  EXPECT_EQ(RunExport(e), 4);
  WriteFileAtomic((ws / kDuplicatesFile).string(), "{\"duplicates\": [1]}");
  ExpectErrorContaining([&] { RunExport(e); }, "duplicate photos");
}

// After `run --holdout`, WS/sparse lacks the held-out views: export writes every camera from
// eval/cameras_all, unless that is stale (a later sfm or import moved sparse/'s cameras).
TEST(Export, WritesTheViewsARunHeldOut) {
  const fs::path capture = Capture();
  const fs::path ws = fs::temp_directory_path() / "export_held_out";
  RunImport(OptionsFor(capture, ws));
  SparseModel all = ReadSparseModelText((ws / "sparse").string());
  WriteSparseModelText(all, (ws / "eval/cameras_all").string());
  SparseModel kept = all;
  RemoveImages({all.images.rbegin()->first}, &kept);
  WriteSparseModelText(kept, (ws / "sparse").string());
  ExportOptions e;
  e.workspace = ws.string();
  e.transforms_path = (ws / "out/transforms.json").string();
  EXPECT_EQ(RunExport(e), 4);
  kept.images.begin()->second.cam_from_world.translation.x() += 0.01;
  WriteSparseModelText(kept, (ws / "sparse").string());
  EXPECT_EQ(RunExport(e), 3);
}

}  // namespace
}  // namespace facemvs
