#include "facemvs/core/exif.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <random>

#include "facemvs/core/error.h"

namespace facemvs {
namespace {

std::vector<uint8_t> Jpeg(int w, int h) {
  cv::Mat image(h, w, CV_8UC3, cv::Scalar(40, 90, 160));
  std::vector<uchar> bytes;
  EXPECT_TRUE(cv::imencode(".jpg", image, bytes));
  return {bytes.begin(), bytes.end()};
}

TEST(Exif, RoundTripsAndStaysAJpeg) {
  ExifFocal f;
  f.focal_mm = 4.25;
  f.focal_35mm = 26;
  f.make = "Phone maker";
  f.model = "Model 12";
  const std::vector<uint8_t> tagged = AddExifFocal(Jpeg(64, 48), f);
  const ExifFocal back = ParseExifFocal(tagged);
  EXPECT_TRUE(back.Known());
  EXPECT_DOUBLE_EQ(back.focal_35mm, 26);
  EXPECT_NEAR(back.focal_mm, 4.25, 1e-9);
  EXPECT_EQ(back.make, "Phone maker");
  EXPECT_EQ(back.model, "Model 12");
  const cv::Mat decoded = cv::imdecode(tagged, cv::IMREAD_COLOR);
  EXPECT_EQ(decoded.cols, 64);
  EXPECT_EQ(decoded.rows, 48);

  const std::string path = (std::filesystem::temp_directory_path() / "exif_test.jpg").string();
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(tagged.data()), tagged.size());
  EXPECT_DOUBLE_EQ(ReadExifFocal(path).focal_35mm, 26);
  std::filesystem::remove(path);
  EXPECT_FALSE(ReadExifFocal(path).Known());
}

TEST(Exif, ReadsBigEndianBlocks) {
  // "MM" TIFF: IFD0 with the Exif pointer, the Exif IFD with a 35 mm focal length of 28 and a
  // 6.86 mm focal length (a rational stored after the IFD).
  const std::vector<uint8_t> tiff = {
      'M',  'M',  0,    42,   0, 0, 0,    8,  // header, IFD0 at 8
      0,    1,    0x87, 0x69, 0, 4, 0,    0,   0, 1,  0, 0,
      0,    26,                                               // IFD0: one entry, Exif IFD at 26
      0,    0,    0,    0,                                    // no next IFD
      0,    2,                                                // Exif IFD at 26: two entries
      0x92, 0x0A, 0,    5,    0, 0, 0,    1,   0, 0,  0, 56,  // FocalLength: rational at 56
      0xA4, 0x05, 0,    3,    0, 0, 0,    1,   0, 28, 0, 0,   // FocalLengthIn35mmFilm: 28
      0,    0,    0,    0,                                    // no next IFD
      0,    0,    0x1A, 0xCC, 0, 0, 0x03, 0xE8};              // 6860 / 1000
  std::vector<uint8_t> jpeg = {0xFF, 0xD8, 0xFF, 0xE1, 0, 0};
  const size_t length = 2 + 6 + tiff.size();
  jpeg[4] = static_cast<uint8_t>(length >> 8), jpeg[5] = static_cast<uint8_t>(length & 0xFF);
  for (char c : std::string("Exif\0\0", 6)) jpeg.push_back(static_cast<uint8_t>(c));
  jpeg.insert(jpeg.end(), tiff.begin(), tiff.end());
  jpeg.insert(jpeg.end(), {0xFF, 0xD9});
  const ExifFocal f = ParseExifFocal(jpeg);
  EXPECT_DOUBLE_EQ(f.focal_35mm, 28);
  EXPECT_NEAR(f.focal_mm, 6.86, 1e-12);
}

TEST(Exif, FocalPixelsKeepTheDiagonalFieldOfView) {
  ExifFocal f;
  f.focal_35mm = 26;  // a phone's main camera
  // 4032 x 3024: 26 mm over the 43.27 mm diagonal of a 36 x 24 mm frame.
  EXPECT_NEAR(f.FocalPixels(4032, 3024), 26 * 5040 / 43.2666, 0.1);
  EXPECT_DOUBLE_EQ(f.FocalPixels(4032, 3024), f.FocalPixels(3024, 4032));
  // 3:2 photos: the 36 mm side maps to the longer side.
  EXPECT_NEAR(f.FocalPixels(1800, 1200), 26.0 / 36 * 1800, 1e-9);
}

TEST(Exif, AbsentOrBrokenBlocksAreNoFocal) {
  EXPECT_FALSE(ParseExifFocal(Jpeg(32, 32)).Known());
  EXPECT_FALSE(ParseExifFocal({}).Known());
  EXPECT_FALSE(ParseExifFocal({0x89, 'P', 'N', 'G'}).Known());
  ExifFocal f;
  f.focal_35mm = 50;
  f.make = "A long enough make";
  const std::vector<uint8_t> tagged = AddExifFocal(Jpeg(32, 32), f);
  // Cut anywhere, or bytes flipped anywhere in the block: no crash, no throw, and a focal
  // length only where one is still readable and sane.
  for (size_t cut = 0; cut < 120; ++cut) {
    const std::vector<uint8_t> part(tagged.begin(), tagged.begin() + cut);
    const ExifFocal g = ParseExifFocal(part);
    if (g.Known()) {
      EXPECT_DOUBLE_EQ(g.focal_35mm, 50);
    }
  }
  std::mt19937 rng(7);
  for (int k = 0; k < 2000; ++k) {
    std::vector<uint8_t> broken = tagged;
    for (int flips = 0; flips < 3; ++flips) broken[6 + rng() % 100] = rng() & 0xFF;
    const ExifFocal g = ParseExifFocal(broken);
    EXPECT_TRUE(g.focal_35mm >= 0 && g.focal_35mm < 10000);
  }
  EXPECT_THROW(AddExifFocal({1, 2, 3, 4}, f), Error);
}

}  // namespace
}  // namespace facemvs
