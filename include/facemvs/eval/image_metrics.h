// Image quality as DESIGN.md defines it. SSIM: Wang et al., "Image Quality Assessment: From
// Error Visibility to Structural Similarity", IEEE TIP 2004, with an 11-tap Gaussian window
// (sigma 1.5), K1 = 0.01, K2 = 0.03, data range 1, population covariances, the mean over
// channels, and the 5-pixel border left out: the convention of scikit-image's
// structural_similarity(gaussian_weights=True, sigma=1.5, use_sample_covariance=False).
#pragma once

#include <opencv2/core/mat.hpp>

namespace facemvs {

// Images are 8-bit (scaled to [0, 1]) or float in [0, 1], 1 or 3 channels, of one size. An
// optional 8-bit mask selects the pixels that count (non-zero); empty means all.
// PSNR = -10 log10(MSE) over the masked pixels and all channels; +inf for identical images.
// SSIM with a mask: both images are blacked out outside it, then the SSIM map is averaged
// over the masked pixels.
double ComputePsnr(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask = cv::Mat());
double ComputeSsim(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask = cv::Mat());
// Per-pixel SSIM averaged over channels (CV_64F), for heat maps.
cv::Mat ComputeSsimMap(const cv::Mat& a, const cv::Mat& b);

}  // namespace facemvs
