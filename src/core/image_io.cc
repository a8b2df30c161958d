#include "facemvs/core/image_io.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {

namespace {

// Larger photos are refused before decoding allocates them (a 30000x30000 header would ask
// for 2.7 GB); 250 megapixels is above any phone's sensor.
constexpr double kMaxPixels = 250e6;

uint32_t BigEndian(const std::string& b, size_t at, int bytes) {
  uint32_t v = 0;
  for (int i = 0; i < bytes; ++i) v = (v << 8) | static_cast<uint8_t>(b[at + i]);
  return v;
}

// Size from a PNG's IHDR or a JPEG's start-of-frame marker, and whether the file ends as its
// format requires (IEND chunk, EOI marker): decoders fill a cut-off file with grey silently.
// Returns false for other formats (left to the decoder).
bool PeekImage(const std::string& b, uint32_t* width, uint32_t* height, bool* complete) {
  static const char kPng[] = "\x89PNG\r\n\x1a\n";
  if (b.size() >= 24 && b.compare(0, 8, kPng, 8) == 0) {
    *width = BigEndian(b, 16, 4), *height = BigEndian(b, 20, 4);
    *complete = b.size() >= 12 && b.find("IEND", b.size() - 12) != std::string::npos;
    return true;
  }
  if (b.size() >= 4 && static_cast<uint8_t>(b[0]) == 0xFF && static_cast<uint8_t>(b[1]) == 0xD8) {
    // Walk the markers to the first scan; the end-of-image marker must follow it somewhere
    // (phones may append data after it, so it need not be the last bytes).
    bool have_size = false;
    size_t i = 2;
    while (i + 9 < b.size()) {
      if (static_cast<uint8_t>(b[i]) != 0xFF) return false;
      const uint8_t marker = static_cast<uint8_t>(b[i + 1]);
      if (marker == 0xFF) {  // fill byte
        ++i;
        continue;
      }
      if (marker == 0xDA) {
        *complete = b.find("\xFF\xD9", i) != std::string::npos;
        return have_size;
      }
      const bool sof = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 &&
                       marker != 0xCC;
      if (sof) {
        *height = BigEndian(b, i + 5, 2), *width = BigEndian(b, i + 7, 2);
        have_size = true;
      }
      i += 2 + BigEndian(b, i + 2, 2);
    }
    *complete = false;  // no scan at all: cut off in the headers
    return true;
  }
  return false;
}

// The formats photos come in, by their first bytes. OpenCV hands anything else to GDAL's
// decoders (DICOM and dozens more), some of which abort on malformed input instead of failing.
bool PhotoFormat(const std::string& b) {
  const auto starts = [&](const char* magic, size_t n, size_t at = 0) {
    return b.size() >= at + n && b.compare(at, n, magic, n) == 0;
  };
  return starts("\xFF\xD8\xFF", 3) ||                                              // JPEG
         starts("\x89PNG\r\n\x1a\n", 8) ||                                         // PNG
         starts("II*\0", 4) || starts("MM\0*", 4) ||                               // TIFF
         starts("BM", 2) ||                                                        // BMP
         (starts("RIFF", 4) && starts("WEBP", 4, 8)) ||                            // WebP
         (b.size() >= 2 && b[0] == 'P' && b[1] >= '1' && b[1] <= '6') ||           // PNM
         starts("\0\0\0\x0CjP  \r\n\x87\n", 12) || starts("\xFF\x4F\xFF\x51", 4);  // JPEG 2000
}

cv::Mat DecodeBytes(const std::string& bytes, const std::string& path, int flags) {
  if (bytes.empty()) ThrowError("Image '", path, "' is empty (0 bytes); replace the file.");
  if (!PhotoFormat(bytes)) {
    ThrowError("Image '", path, "' is not a JPEG, PNG, TIFF, BMP, WebP, PNM or JPEG 2000 file ",
               "(corrupt, or another format); convert it to JPEG or PNG.");
  }
  uint32_t width = 0, height = 0;
  bool complete = true;
  if (PeekImage(bytes, &width, &height, &complete)) {
    if (double(width) * height > kMaxPixels) {
      ThrowError("Image '", path, "' claims ", width, "x", height, " pixels, more than ",
                 kMaxPixels / 1e6, " megapixels; resize it or check that the file is intact.");
    }
    if (!complete) {
      ThrowError("Image '", path, "' is truncated (its end marker is missing); replace the file.");
    }
  }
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

cv::Mat Decode(const std::string& path, int flags) {
  if (!FileExists(path)) {
    ThrowError("Image '", path, "' does not exist; check the path.");
  }
  return DecodeBytes(ReadFileToString(path), path, flags);
}

}  // namespace

cv::Mat ReadImage(const std::string& path) {
  cv::Mat image = Decode(path, cv::IMREAD_COLOR);
  FACEMVS_CHECK(image.type() == CV_8UC3);
  return image;
}

cv::Mat DecodeImage(const std::string& bytes, const std::string& source) {
  cv::Mat image = DecodeBytes(bytes, source, cv::IMREAD_COLOR);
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
