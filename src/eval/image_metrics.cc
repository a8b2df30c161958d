#include "facemvs/eval/image_metrics.h"

#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "facemvs/core/error.h"

namespace facemvs {
namespace {

constexpr int kWindow = 11;
constexpr double kSigma = 1.5;
constexpr int kPad = (kWindow - 1) / 2;

cv::Mat ToUnitDouble(const cv::Mat& image) {
  cv::Mat out;
  if (image.depth() == CV_8U) {
    image.convertTo(out, CV_64F, 1.0 / 255.0);
  } else if (image.depth() == CV_32F || image.depth() == CV_64F) {
    image.convertTo(out, CV_64F);
  } else {
    ThrowError("Image metrics take 8-bit or float images.");
  }
  return out;
}

void CheckPair(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  if (a.empty() || b.empty()) ThrowError("Cannot compare an empty image.");
  if (a.size() != b.size() || a.channels() != b.channels()) {
    ThrowError("Images of different sizes or channel counts cannot be compared (", a.cols, "x",
               a.rows, "x", a.channels(), " vs ", b.cols, "x", b.rows, "x", b.channels(), ").");
  }
  if (!mask.empty() && (mask.size() != a.size() || mask.type() != CV_8U)) {
    ThrowError("The evaluation mask must be 8-bit and of the images' size.");
  }
}

cv::Mat Blur(const cv::Mat& m) {
  static const cv::Mat kernel = cv::getGaussianKernel(kWindow, kSigma, CV_64F);
  cv::Mat out;
  // scipy.ndimage's 'reflect' mode (d c b a | a b c d) is OpenCV's BORDER_REFLECT.
  cv::sepFilter2D(m, out, CV_64F, kernel, kernel, cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
  return out;
}

// SSIM map per channel.
std::vector<cv::Mat> SsimMaps(const cv::Mat& a, const cv::Mat& b) {
  const double c1 = std::pow(0.01, 2), c2 = std::pow(0.03, 2);
  std::vector<cv::Mat> ca, cb, maps;
  cv::split(ToUnitDouble(a), ca);
  cv::split(ToUnitDouble(b), cb);
  for (size_t c = 0; c < ca.size(); ++c) {
    const cv::Mat& x = ca[c];
    const cv::Mat& y = cb[c];
    const cv::Mat ux = Blur(x), uy = Blur(y);
    const cv::Mat uxx = Blur(x.mul(x)), uyy = Blur(y.mul(y)), uxy = Blur(x.mul(y));
    const cv::Mat vx = uxx - ux.mul(ux), vy = uyy - uy.mul(uy), vxy = uxy - ux.mul(uy);
    const cv::Mat num = (2 * ux.mul(uy) + c1).mul(2 * vxy + c2);
    const cv::Mat den = (ux.mul(ux) + uy.mul(uy) + c1).mul(vx + vy + c2);
    cv::Mat s;
    cv::divide(num, den, s);
    maps.push_back(s);
  }
  return maps;
}

}  // namespace

double ComputePsnr(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  CheckPair(a, b, mask);
  const cv::Mat da = ToUnitDouble(a), db = ToUnitDouble(b);
  cv::Mat diff = da - db;
  diff = diff.mul(diff);
  const int channels = a.channels();
  double sum = 0;
  int64_t count = 0;
  for (int y = 0; y < diff.rows; ++y) {
    const double* row = diff.ptr<double>(y);
    const uint8_t* m = mask.empty() ? nullptr : mask.ptr<uint8_t>(y);
    for (int x = 0; x < diff.cols; ++x) {
      if (m && !m[x]) continue;
      for (int c = 0; c < channels; ++c) sum += row[x * channels + c];
      count += channels;
    }
  }
  if (count == 0) ThrowError("The evaluation mask selects no pixels.");
  const double mse = sum / count;
  if (mse == 0) return std::numeric_limits<double>::infinity();
  return -10 * std::log10(mse);
}

cv::Mat ComputeSsimMap(const cv::Mat& a, const cv::Mat& b) {
  CheckPair(a, b, cv::Mat());
  const std::vector<cv::Mat> maps = SsimMaps(a, b);
  cv::Mat mean = cv::Mat::zeros(a.size(), CV_64F);
  for (const cv::Mat& m : maps) mean += m;
  return mean / static_cast<double>(maps.size());
}

double ComputeSsim(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  CheckPair(a, b, mask);
  if (a.rows <= 2 * kPad || a.cols <= 2 * kPad) {
    ThrowError("SSIM needs images larger than ", kWindow, "x", kWindow, " pixels.");
  }
  // Outside the mask both images are set to black, so that windows straddling the mask's
  // border compare only what is measured.
  // (Fresh buffers: assigning Mat::zeros to a Mat that shares the caller's pixels would
  // zero the caller's image.)
  cv::Mat ma = a, mb = b;
  if (!mask.empty()) {
    ma = cv::Mat(a.size(), a.type(), cv::Scalar::all(0));
    mb = cv::Mat(b.size(), b.type(), cv::Scalar::all(0));
    a.copyTo(ma, mask);
    b.copyTo(mb, mask);
  }
  const std::vector<cv::Mat> maps = SsimMaps(ma, mb);
  const cv::Rect inner(kPad, kPad, a.cols - 2 * kPad, a.rows - 2 * kPad);
  double total = 0;
  for (const cv::Mat& map : maps) {
    const cv::Mat crop = map(inner);
    if (mask.empty()) {
      total += cv::mean(crop)[0];
    } else {
      const cv::Mat m = mask(inner);
      if (cv::countNonZero(m) == 0) ThrowError("The evaluation mask selects no pixels.");
      total += cv::mean(crop, m)[0];
    }
  }
  return total / static_cast<double>(maps.size());
}

}  // namespace facemvs
