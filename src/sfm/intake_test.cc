#include "facemvs/sfm/intake.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "expect_error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/face/landmarks.h"
#include "facemvs/sfm/sfm.h"
#include "facemvs/synth/synth.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

// Eight photos round the built-in head (60 degrees, every face seen), then what real folders
// hold: the same photo twice, once more at half size, a photo out of focus, and one stored
// lying on its side.
fs::path Photos() {
  const fs::path dir = fs::temp_directory_path() / "intake";
  fs::remove_all(dir);
  SynthOptions o;
  o.out_dir = (dir / "capture").string();
  o.views = 8;
  o.arc_deg = 60;
  o.width = 640, o.height = 480;
  o.calibration_views = 0;
  RunSynth(o, MakeBuiltinSubject());
  const fs::path photos = dir / "photos";
  fs::copy(dir / "capture/images", photos);
  fs::copy_file(photos / "view_003.png", photos / "view_003_again.png");
  cv::Mat blurred;
  cv::GaussianBlur(ReadImage((photos / "view_004.png").string()), blurred, cv::Size(), 4.0);
  WriteImage((photos / "view_004_blurred.png").string(), blurred);
  cv::Mat side;
  cv::rotate(ReadImage((photos / "view_002.png").string()), side, cv::ROTATE_90_COUNTERCLOCKWISE);
  WriteImage((photos / "view_002_side.png").string(), side);
  cv::Mat half;
  cv::resize(ReadImage((photos / "view_006.png").string()), half, cv::Size(320, 240), 0, 0,
             cv::INTER_AREA);
  WriteImage((photos / "view_006_half.png").string(), half);
  return photos;
}

TEST(PhotoScreen, DuplicateBlurredAndSidewaysPhotos) {
  const fs::path photos = Photos();
  LandmarkDetectorOptions d;
  d.max_upsample = 0;
  const LandmarkDetector detector(d);
  const PhotoScreen s = ScreenPhotos(ListImages(photos.string()), PhotoScreenOptions(), &detector);
  ASSERT_EQ(s.dropped.size(), 3u);
  ASSERT_TRUE(s.dropped.count("view_003_again.png"));
  EXPECT_NE(s.dropped.at("view_003_again.png").find("view_003.png"), std::string::npos);
  // The copy at the same size can take its twin's camera; the resized one cannot.
  const std::map<std::string, std::string> copies = {{"view_003_again.png", "view_003.png"}};
  EXPECT_EQ(s.duplicate_of, copies);
  ASSERT_TRUE(s.dropped.count("view_006_half.png"));
  EXPECT_NE(s.dropped.at("view_006_half.png").find("'view_006.png' at 320x240"),
            std::string::npos);
  ASSERT_TRUE(s.dropped.count("view_004_blurred.png"));
  EXPECT_NE(s.dropped.at("view_004_blurred.png").find("blurred"), std::string::npos);
  EXPECT_LT(s.sharpness.at("view_004_blurred.png"), 0.15);
  // The capture's own photos vary little in sharpness and none is turned.
  for (int i = 0; i < 8; ++i) {
    const std::string name = "view_00" + std::to_string(i) + ".png";
    EXPECT_GT(s.sharpness.at(name), 0.5) << name;
    EXPECT_FALSE(s.dropped.count(name)) << name;
  }
  ASSERT_EQ(s.rotation_deg.size(), 1u);
  EXPECT_EQ(s.rotation_deg.at("view_002_side.png"), 90);
  EXPECT_EQ(s.kept.size(), 9u);
  // Without a detector nothing is turned; with the checks off nothing is dropped.
  PhotoScreenOptions off;
  off.duplicate_max_difference = 0;
  off.blur_min_ratio = 0;
  const PhotoScreen all = ScreenPhotos(ListImages(photos.string()), off, nullptr);
  EXPECT_EQ(all.kept.size(), 12u);
  EXPECT_TRUE(all.rotation_deg.empty());
  off.blur_min_ratio = 1.5;
  ExpectErrorContaining([&] { ScreenPhotos({}, off, nullptr); }, "blur");
  fs::remove_all(photos.parent_path());
}

// Phone photos record their lens; a shared start is taken only when every photo records the
// same one.
TEST(Intake, CommonExifFocal) {
  const fs::path dir = fs::temp_directory_path() / "intake_exif";
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::vector<uchar> plain;
  cv::imencode(".jpg", cv::Mat(48, 64, CV_8UC3, cv::Scalar(90, 120, 200)), plain);
  const auto write = [&](const std::string& name, double focal_35mm) {
    std::vector<uint8_t> bytes(plain.begin(), plain.end());
    if (focal_35mm > 0) {
      ExifFocal f;
      f.focal_35mm = focal_35mm;
      bytes = AddExifFocal(bytes, f);
    }
    const std::string path = (dir / name).string();
    WriteFileAtomic(path, std::string(bytes.begin(), bytes.end()));
    return path;
  };
  const std::string a = write("a.jpg", 26), b = write("b.jpg", 26), zoom = write("c.jpg", 52),
                    none = write("d.jpg", 0);
  std::string note;
  EXPECT_DOUBLE_EQ(CommonExifFocal({a, b}, &note).focal_35mm, 26);
  EXPECT_NE(note.find("26 mm"), std::string::npos) << note;
  EXPECT_FALSE(CommonExifFocal({a, b, zoom}, &note).Known());
  EXPECT_NE(note.find("2 different focal lengths"), std::string::npos) << note;
  EXPECT_FALSE(CommonExifFocal({a, none, b}, &note).Known());
  EXPECT_NE(note.find("1 of 3 photos record no focal length"), std::string::npos) << note;
  EXPECT_FALSE(CommonExifFocal({none}, &note).Known());
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
