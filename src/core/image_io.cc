#include "facemvs/core/image_io.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {

namespace {
cv::Mat Decode(const std::string& path, int flags) {
  if (!FileExists(path)) {
    ThrowError("Image '", path, "' does not exist; check the path.");
  }
  const std::string bytes = ReadFileToString(path);
  if (bytes.empty()) ThrowError("Image '", path, "' is empty (0 bytes); replace the file.");
  cv::Mat image;
  try {
    image = cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8U,
                                 const_cast<char*>(bytes.data())),
                         flags);
  } catch (const cv::Exception&) {
    image.release();
  }
  if (image.empty()) {
    ThrowError("Image '", path,
               "' cannot be decoded (corrupt, truncated or not an image); replace the file.");
  }
  return image;
}
}  // namespace

cv::Mat ReadImage(const std::string& path) {
  cv::Mat image = Decode(path, cv::IMREAD_COLOR);
  FACEMVS_CHECK(image.type() == CV_8UC3);
  return image;
}

cv::Mat ReadGrayImage(const std::string& path) { return Decode(path, cv::IMREAD_GRAYSCALE); }

void WriteImage(const std::string& path, const cv::Mat& image) {
  cv::Mat out = image;
  if (image.depth() == CV_32F || image.depth() == CV_64F) out = ToByte(image);
  if (out.depth() != CV_8U) ThrowError("Cannot write '", path, "': only 8-bit images are written.");
  std::string ext = FileExtensionLower(path);
  if (ext.empty()) ext = ".png";
  std::vector<uchar> bytes;
  if (!cv::imencode(ext, out, bytes)) {
    ThrowError("Cannot encode image '", path, "'; use a .png or .jpg file name.");
  }
  WriteFileAtomic(path, std::string(bytes.begin(), bytes.end()));
}

cv::Mat ToFloat(const cv::Mat& image8) {
  cv::Mat out;
  image8.convertTo(out, CV_32F, 1.0 / 255.0);
  return out;
}

cv::Mat ToByte(const cv::Mat& image_float) {
  cv::Mat out;
  image_float.convertTo(out, CV_8U, 255.0);  // saturating, rounds to nearest
  return out;
}

}  // namespace facemvs
