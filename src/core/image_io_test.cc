#include "facemvs/core/image_io.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "expect_error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

std::string Encode(const cv::Mat& image, const std::string& ext) {
  std::vector<uchar> bytes;
  EXPECT_TRUE(cv::imencode(ext, image, bytes));
  return std::string(bytes.begin(), bytes.end());
}

// A PNG chunk (length, type, data, CRC).
std::string Chunk(const std::string& type, const std::string& data) {
  std::string out;
  const auto u32 = [&](uint32_t v) {
    for (int s = 24; s >= 0; s -= 8) out.push_back(static_cast<char>(v >> s));
  };
  u32(static_cast<uint32_t>(data.size()));
  const std::string body = type + data;
  out += body;
  u32(0);  // no CRC: the size check comes before any decoder reads the chunk
  return out;
}

class ImageFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / "facemvs_image_io_test";
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    image_ = cv::Mat(48, 64, CV_8UC3, cv::Scalar(60, 80, 120));
    cv::circle(image_, cv::Point(30, 20), 10, cv::Scalar(200, 10, 10), -1);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Write(const std::string& name, const std::string& bytes) {
    const std::string path = (dir_ / name).string();
    WriteFileAtomic(path, bytes);
    return path;
  }
  fs::path dir_;
  cv::Mat image_;
};

TEST_F(ImageFiles, TruncatedJpegAndPngAreRefused) {
  const std::string jpg = Encode(image_, ".jpg"), png = Encode(image_, ".png");
  EXPECT_EQ(ReadImage(Write("ok.jpg", jpg)).size(), image_.size());
  ExpectErrorContaining([&] { ReadImage(Write("cut.jpg", jpg.substr(0, jpg.size() / 2))); }, "truncated");
  ExpectErrorContaining([&] { ReadImage(Write("cut.png", png.substr(0, png.size() - 20))); }, "truncated");
  ExpectErrorContaining([&] { ReadImage(Write("empty.jpg", "")); }, "empty");
  ExpectErrorContaining([&] { ReadImage(Write("text.jpg", "not an image at all")); },
                        "not a JPEG, PNG");
  ExpectErrorContaining([&] { ReadImage(Write("bad.bmp", "BM" + std::string(100, 'x'))); },
                        "cannot be decoded");
  // DICOM (its magic at byte 128) reached GDAL's decoder, which aborted on this fuzzer input.
  ExpectErrorContaining([&] { ReadImage(Write("dicom.jpg", std::string(128, 'I') + "DICM")); },
                        "not a JPEG, PNG");
  // Data appended after the end marker (phones' motion photos) is not truncation.
  EXPECT_EQ(ReadImage(Write("motion.jpg", jpg + std::string(300, '\0') + "ftypmp42 video")).size(),
            image_.size());
  // A PNG named .jpg is read by its content.
  EXPECT_EQ(ReadImage(Write("png_named.jpg", png)).size(), image_.size());
}

TEST_F(ImageFiles, HugeHeaderRefusedBeforeDecoding) {
  std::string ihdr;
  for (uint32_t v : {30000u, 30000u}) {
    for (int s = 24; s >= 0; s -= 8) ihdr.push_back(static_cast<char>(v >> s));
  }
  ihdr += std::string("\x08\x02\x00\x00\x00", 5);
  const std::string png = std::string("\x89PNG\r\n\x1a\n", 8) + Chunk("IHDR", ihdr) +
                          Chunk("IDAT", std::string(16, '\0')) + Chunk("IEND", "");
  ExpectErrorContaining([&] { ReadImage(Write("huge.png", png)); }, "30000x30000");
}

TEST_F(ImageFiles, GrayscaleSixteenBitAndExifOrientation) {
  cv::Mat gray;
  cv::cvtColor(image_, gray, cv::COLOR_BGR2GRAY);
  const cv::Mat g = ReadImage(Write("gray.png", Encode(gray, ".png")));
  EXPECT_EQ(g.type(), CV_8UC3);
  cv::Mat deep;
  image_.convertTo(deep, CV_16UC3, 257);
  const cv::Mat d = ReadImage(Write("deep.png", Encode(deep, ".png")));
  ASSERT_EQ(d.type(), CV_8UC3);
  EXPECT_LE(cv::norm(d, image_, cv::NORM_INF), 1.0);
  // EXIF orientation 6 (rotate 90 degrees clockwise to display): a 64x48 JPEG reads as 48x64.
  std::string jpg = Encode(image_, ".jpg");
  const std::string tiff = std::string("MM\x00\x2a\x00\x00\x00\x08", 8) + std::string("\x00\x01", 2) +
                           std::string("\x01\x12\x00\x03\x00\x00\x00\x01\x00\x06\x00\x00", 12) +
                           std::string(4, '\0');
  const std::string payload = std::string("Exif\0\0", 6) + tiff;
  std::string app1 = "\xFF\xE1";
  app1.push_back(static_cast<char>((payload.size() + 2) >> 8));
  app1.push_back(static_cast<char>((payload.size() + 2) & 0xFF));
  jpg.insert(2, app1 + payload);
  const cv::Mat rotated = ReadImage(Write("rotated.jpg", jpg));
  EXPECT_EQ(rotated.cols, 48);
  EXPECT_EQ(rotated.rows, 64);
}

}  // namespace
}  // namespace facemvs
