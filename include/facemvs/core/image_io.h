// Image files through OpenCV, with the project's error policy and atomic writes.
#pragma once

#include <opencv2/core/mat.hpp>
#include <string>

namespace facemvs {

// Reads a colour image as 8-bit BGR (grayscale is expanded, EXIF orientation applied).
cv::Mat ReadImage(const std::string& path);
// The same from the file's bytes; `source` names it in errors.
cv::Mat DecodeImage(const std::string& bytes, const std::string& source);
// Reads an 8-bit single-channel image (a mask).
cv::Mat ReadGrayImage(const std::string& path);
// Writes 8-bit images (1 or 3 channels); float images in [0, 1] are rounded to 8 bits.
void WriteImage(const std::string& path, const cv::Mat& image);
// Float BGR in [0, 1] from 8-bit.
cv::Mat ToFloat(const cv::Mat& image8);
cv::Mat ToByte(const cv::Mat& image_float);

}  // namespace facemvs
