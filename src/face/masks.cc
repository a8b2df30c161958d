#include "facemvs/face/masks.h"

#include <cmath>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "facemvs/core/error.h"
#include "facemvs/core/rng.h"

namespace facemvs {
namespace {

struct Gaussian {
  double weight;
  double mu[3];
  double det;
  double inv[3][3];
};

// The term project's parameters (YCbCr in 0-255, Y first).
const Gaussian kSkin[4] = {
    {0.24063933, {113.71862, 103.39613, 164.08226}, 5692842.5,
     {{0.0019472069, 0.0020450759, -0.00060243998},
      {0.0020450759, 0.017700525, 0.0051420014},
      {-0.00060243998, 0.0051420014, 0.0081308950}}},
    {0.16365987, {150.19858, 105.18467, 155.51428}, 5851930.5,
     {{0.0027110141, 0.0011036990, 0.0023122299},
      {0.0011036990, 0.010707724, 0.010742856},
      {0.0023122299, 0.010742856, 0.017481629}}},
    {0.26034665, {183.92976, 107.62468, 152.71820}, 2329131.,
     {{0.0048026871, 0.00022935172, 0.0077668377},
      {0.00022935172, 0.011729696, 0.0081661865},
      {0.0077668377, 0.0081661865, 0.025374353}}},
    {0.33535415, {114.90524, 113.59782, 151.38217}, 1585971.,
     {{0.0011989699, 0.0022453172, -0.0010748957},
      {0.0022453172, 0.047758564, 0.020332102},
      {-0.0010748957, 0.020332102, 0.024502251}}}};

const Gaussian kNonSkin[4] = {
    {0.12791070, {99.200851, 112.07533, 140.20602}, 458703648.,
     {{0.00085371657, 0.00071197288, 0.00023958916},
      {0.00071197288, 0.0025935620, 0.00076557708},
      {0.00023958916, 0.00076557708, 0.0015042332}}},
    {0.31130761, {110.91392, 125.52969, 130.19237}, 6466488.,
     {{0.00024650150, 0.00045542428, 0.00015019422},
      {0.00045542428, 0.026412144, 0.018419769},
      {0.00015019422, 0.018419769, 0.037497383}}},
    {0.34245777, {129.75864, 129.96107, 126.96808}, 90611376.,
     {{0.00037054974, 0.00038146760, 0.00040408765},
      {0.00038146760, 0.0085505722, 0.0079136286},
      {0.00040408765, 0.0079136286, 0.010982352}}},
    {0.21832393, {112.29587, 128.85121, 129.05431}, 133097.63,
     {{0.00013709733, 0.00051228428, 0.00012777430},
      {0.00051228428, 0.28237113, 0.10528370},
      {0.00012777430, 0.10528370, 0.23468947}}}};

constexpr double kPriorSkin = 0.8;

// Per component: log(weight / ((2 pi)^(3/2) sqrt(det))), computed once.
struct Mixture {
  float log_factor[4];
  float mu[4][3];
  float inv[4][3][3];
  explicit Mixture(const Gaussian (&g)[4], double prior) {
    for (int c = 0; c < 4; ++c) {
      log_factor[c] = static_cast<float>(std::log(prior * g[c].weight) -
                                         1.5 * std::log(2 * M_PI) - 0.5 * std::log(g[c].det));
      for (int i = 0; i < 3; ++i) {
        mu[c][i] = static_cast<float>(g[c].mu[i]);
        for (int j = 0; j < 3; ++j) inv[c][i][j] = static_cast<float>(g[c].inv[i][j]);
      }
    }
  }
  // log(prior * likelihood) of one YCbCr value.
  float LogDensity(float y, float cb, float cr) const {
    float best = -1e30f, terms[4];
    for (int c = 0; c < 4; ++c) {
      const float d0 = y - mu[c][0], d1 = cb - mu[c][1], d2 = cr - mu[c][2];
      const float q = d0 * (inv[c][0][0] * d0 + 2 * inv[c][0][1] * d1 + 2 * inv[c][0][2] * d2) +
                      d1 * (inv[c][1][1] * d1 + 2 * inv[c][1][2] * d2) + d2 * inv[c][2][2] * d2;
      terms[c] = log_factor[c] - 0.5f * q;
      best = std::max(best, terms[c]);
    }
    float sum = 0;
    for (float t : terms) sum += std::exp(t - best);
    return best + std::log(sum);
  }
};

}  // namespace

float ExactSkinPosterior(float b, float g, float r) {
  static const Mixture skin(kSkin, kPriorSkin), non_skin(kNonSkin, 1 - kPriorSkin);
  // BT.601 with studio swing, as the term project computes it.
  const float yy = 16.0f + (65.481f * r + 128.553f * g + 24.966f * b) / 255.0f;
  const float cb = 128.0f + (-37.797f * r - 74.203f * g + 112.0f * b) / 255.0f;
  const float cr = 128.0f + (112.0f * r - 93.786f * g - 18.214f * b) / 255.0f;
  return 1.0f / (1.0f + std::exp(non_skin.LogDensity(yy, cb, cr) - skin.LogDensity(yy, cb, cr)));
}

cv::Mat SkinPosterior(const cv::Mat& bgr) {
  if (bgr.empty() || bgr.type() != CV_8UC3) ThrowError("The skin model needs an 8-bit colour image.");
  // The posterior depends on the colour only: a table over 7 bits per channel (bin centres),
  // built once, replaces eight exponentials per pixel by one lookup.
  static const std::vector<float> table = [] {
    std::vector<float> t(size_t{1} << 21);
    cv::parallel_for_(cv::Range(0, 128), [&](const cv::Range& range) {
      for (int b = range.start; b < range.end; ++b) {
        for (int g = 0; g < 128; ++g) {
          for (int r = 0; r < 128; ++r) {
            t[(static_cast<size_t>(b) << 14) | (g << 7) | r] =
                ExactSkinPosterior(2 * b + 0.5f, 2 * g + 0.5f, 2 * r + 0.5f);
          }
        }
      }
    });
    return t;
  }();
  cv::Mat posterior(bgr.size(), CV_32F);
  cv::parallel_for_(cv::Range(0, bgr.rows), [&](const cv::Range& range) {
    for (int y = range.start; y < range.end; ++y) {
      const cv::Vec3b* row = bgr.ptr<cv::Vec3b>(y);
      float* out = posterior.ptr<float>(y);
      for (int x = 0; x < bgr.cols; ++x) {
        out[x] = table[(static_cast<size_t>(row[x][0] >> 1) << 14) | ((row[x][1] >> 1) << 7) |
                       (row[x][2] >> 1)];
      }
    }
  });
  return posterior;
}

void FaceMaskOptions::Check() const {
  if (!(skin_threshold > 0 && skin_threshold < 1)) ThrowError("The skin threshold must be in (0, 1).");
  if (forehead_fraction < 0 || dilate_fraction < 0) ThrowError("Mask fractions must not be negative.");
}

cv::Mat FaceMask(const cv::Mat& bgr, const Landmarks2D& lm, const FaceMaskOptions& options,
                 const std::vector<Eigen::Vector2d>& extra_hull_points) {
  options.Check();
  // Hull: jaw line and brows, the brows raised by the forehead.
  const Eigen::Vector2d up_vector = lm[27] - lm[8];
  const double face_width = (lm[16] - lm[0]).norm();
  std::vector<cv::Point> points;
  for (int i = 0; i < 17; ++i) points.emplace_back(cvRound(lm[i].x() - 0.5), cvRound(lm[i].y() - 0.5));
  for (int i = 17; i < 27; ++i) {
    const Eigen::Vector2d p = lm[i] + options.forehead_fraction * up_vector;
    points.emplace_back(cvRound(p.x() - 0.5), cvRound(p.y() - 0.5));
    points.emplace_back(cvRound(lm[i].x() - 0.5), cvRound(lm[i].y() - 0.5));
  }
  for (const Eigen::Vector2d& p : extra_hull_points) {
    points.emplace_back(cvRound(p.x() - 0.5), cvRound(p.y() - 0.5));
  }
  std::vector<cv::Point> hull;
  cv::convexHull(points, hull);
  cv::Mat region(bgr.size(), CV_8U, cv::Scalar(0));
  cv::fillConvexPoly(region, hull, cv::Scalar(255));
  const int dilate = std::max(1, static_cast<int>(options.dilate_fraction * face_width));
  cv::dilate(region, region,
             cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * dilate + 1, 2 * dilate + 1)));

  return FaceMaskInRegion(bgr, region, face_width, options);
}

cv::Mat FaceMaskInRegion(const cv::Mat& bgr, const cv::Mat& region, double face_width,
                         const FaceMaskOptions& options) {
  options.Check();
  FACEMVS_CHECK(region.type() == CV_8U && region.size() == bgr.size());
  cv::Mat skin = SkinPosterior(bgr) > options.skin_threshold;
  cv::Mat mask = skin & region;
  const int inside = cv::countNonZero(region);
  if (inside == 0) return region.clone();
  if (cv::countNonZero(mask) < options.min_skin_fraction * inside) return region.clone();
  // Clean-up: open away speckle, close gaps, keep the largest region, fill its holes.
  const int k = std::max(3, static_cast<int>(0.03 * face_width)) | 1;
  cv::morphologyEx(mask, mask, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, {k, k}));
  cv::morphologyEx(mask, mask, cv::MORPH_CLOSE,
                   cv::getStructuringElement(cv::MORPH_ELLIPSE, {3 * k, 3 * k}));
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(mask.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
  if (contours.empty()) return region.clone();
  size_t largest = 0;
  for (size_t i = 1; i < contours.size(); ++i) {
    if (cv::contourArea(contours[i]) > cv::contourArea(contours[largest])) largest = i;
  }
  cv::Mat out(bgr.size(), CV_8U, cv::Scalar(0));
  cv::drawContours(out, contours, static_cast<int>(largest), cv::Scalar(255), cv::FILLED);
  return out & region;
}

void SubjectMaskOptions::Check() const {
  if (max_size < 64 || iterations < 1 || !(density_cell > 0) || !(density_fraction > 0) ||
      !(band > 0) || !(splat_spacings > 0) || !(close_spacings > 0)) {
    ThrowError("Subject mask options must be positive (max size at least 64).");
  }
}

namespace {

// The largest region, its holes filled (8-bit, 255).
cv::Mat LargestFilledRegion(const cv::Mat& binary) {
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(binary.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  cv::Mat filled(binary.size(), CV_8U, cv::Scalar(0));
  if (contours.empty()) return filled;
  size_t largest = 0;
  for (size_t i = 1; i < contours.size(); ++i) {
    if (cv::contourArea(contours[i]) > cv::contourArea(contours[largest])) largest = i;
  }
  cv::drawContours(filled, contours, static_cast<int>(largest), cv::Scalar(255), cv::FILLED);
  return filled;
}

}  // namespace

cv::Mat SubjectMask(const cv::Mat& bgr, const std::vector<Eigen::Vector2d>& subject_pixels,
                    const SubjectMaskOptions& o) {
  o.Check();
  const double scale = std::min(1.0, static_cast<double>(o.max_size) / std::max(bgr.cols, bgr.rows));
  cv::Mat small;
  cv::resize(bgr, small, cv::Size(), scale, scale, scale < 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
  if (small.channels() == 1) cv::cvtColor(small, small, cv::COLOR_GRAY2BGR);
  // Where the points crowd: the subject's surface carries most of them, the table and walls
  // around it few, scattered ones. Their density on a coarse grid, smoothed, the largest
  // dense region.
  const double cell = std::max(2.0, o.density_cell * std::max(small.cols, small.rows));
  const cv::Size grid(static_cast<int>(std::ceil(small.cols / cell)),
                      static_cast<int>(std::ceil(small.rows / cell)));
  cv::Mat density(grid, CV_32F, cv::Scalar(0));
  int inside = 0;
  for (const Eigen::Vector2d& p : subject_pixels) {
    const double x = p.x() * scale, y = p.y() * scale;  // pixel centres at +0.5 (COLMAP)
    if (x < 0 || y < 0 || x >= small.cols || y >= small.rows) continue;
    density.at<float>(static_cast<int>(y / cell), static_cast<int>(x / cell)) += 1;
    ++inside;
  }
  if (inside < 3) return cv::Mat();
  cv::GaussianBlur(density, density, cv::Size(0, 0), 2.0);
  std::vector<float> values;
  for (int y = 0; y < density.rows; ++y) {
    for (int x = 0; x < density.cols; ++x) {
      if (density.at<float>(y, x) > 0) values.push_back(density.at<float>(y, x));
    }
  }
  std::nth_element(values.begin(), values.begin() + values.size() * 95 / 100, values.end());
  const float threshold = static_cast<float>(o.density_fraction) * values[values.size() * 95 / 100];
  cv::Mat dense = LargestFilledRegion(density > threshold);
  // Bays where few features were found (a shadowed side) closed: the subject is one body.
  const cv::Rect cells = cv::boundingRect(dense);
  const int close = std::max(1, static_cast<int>(std::lround(0.1 * std::max(cells.width, cells.height))));
  cv::morphologyEx(dense, dense, cv::MORPH_CLOSE,
                   cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * close + 1, 2 * close + 1}));
  dense = LargestFilledRegion(dense);
  cv::resize(dense, dense, small.size(), 0, 0, cv::INTER_LINEAR);
  dense = dense > 127;
  if (cv::countNonZero(dense) == 0) return cv::Mat();
  // The grid's outline is a cell or two loose. The points themselves give it: each grows to a
  // disc of a few point spacings (the spacing from the region's area and the points in it),
  // and the discs' union, closed, is the subject's outline wherever features were found.
  cv::Mat hits(small.size(), CV_8U, cv::Scalar(255));
  int in_dense = 0;
  for (const Eigen::Vector2d& p : subject_pixels) {
    const int x = static_cast<int>(p.x() * scale), y = static_cast<int>(p.y() * scale);
    if (x < 0 || y < 0 || x >= small.cols || y >= small.rows) continue;
    hits.at<uint8_t>(y, x) = 0;
    in_dense += dense.at<uint8_t>(y, x) > 0;
  }
  const double spacing =
      std::sqrt(cv::countNonZero(dense) / std::max(1.0, static_cast<double>(in_dense)));
  // Small discs, their gaps closed as if wide: a disc reaching past the outline hands GrabCut
  // background as probable subject, and it kept pale panels beside the Buddha's profile
  // (00062: 2.9 % of its mask).
  const int splat = std::max(2, static_cast<int>(std::lround(o.splat_spacings * spacing)));
  const int radius = std::max(splat, static_cast<int>(std::lround(o.close_spacings * spacing)));
  cv::Mat distance;
  cv::distanceTransform(hits, distance, cv::DIST_L2, 3);
  cv::Mat splats = distance < splat;
  const cv::Mat round =
      cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * radius + 1, 2 * radius + 1});
  cv::morphologyEx(splats, splats, cv::MORPH_CLOSE, round);
  cv::Mat grid_grown;
  cv::dilate(dense, grid_grown, round);
  dense = LargestFilledRegion(splats & grid_grown);
  if (cv::countNonZero(dense) == 0) return cv::Mat();
  // GrabCut (Rother et al., "GrabCut", SIGGRAPH 2004) settles the outline: the region's core is
  // subject, a band around its edge either, the rest of the photo background.
  const cv::Rect box = cv::boundingRect(dense);
  const int band = std::max(
      {2, radius, static_cast<int>(std::lround(o.band * std::max(box.width, box.height)))});
  const cv::Mat disc = cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * band + 1, 2 * band + 1});
  cv::Mat grown, core;
  cv::dilate(dense, grown, disc);
  cv::erode(dense, core, disc);
  cv::Mat labels(small.size(), CV_8U, cv::Scalar(cv::GC_BGD));
  labels.setTo(cv::GC_PR_BGD, grown);
  labels.setTo(cv::GC_PR_FGD, dense);
  labels.setTo(cv::GC_FGD, core);
  cv::Mat background, foreground;
  {
    ScopedRngSeed seeded(0x5eed);  // GrabCut's k-means draws from it: the same mask every run
    cv::grabCut(small, labels, cv::Rect(), background, foreground, o.iterations,
                cv::GC_INIT_WITH_MASK);
  }
  cv::Mat out;
  cv::resize(LargestFilledRegion((labels == cv::GC_FGD) | (labels == cv::GC_PR_FGD)), out,
             bgr.size(), 0, 0, cv::INTER_LINEAR);
  return out > 127;
}

}  // namespace facemvs
