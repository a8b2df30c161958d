#include "facemvs/sfm/pair_selection.h"

#include <algorithm>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>

#include "facemvs/core/error.h"
#include "facemvs/core/progress.h"
#include "matching.h"
#include "union_find.h"

namespace facemvs {

void PairSelectionOptions::Check() const {
  if (max_side < 64) ThrowError("The pair selection's copies must be at least 64 pixels long.");
  if (max_features < 50) ThrowError("The pair selection needs at least 50 features per photo.");
  if (neighbours < 1) ThrowError("Each photo must keep at least one partner to match.");
  if (min_inliers < 8) ThrowError("A scored pair needs at least 8 inliers (the eight-point set).");
  if (!(ratio > 0 && ratio <= 1)) ThrowError("The ratio test's ratio must be in (0, 1].");
  if (!(epipolar_px > 0)) ThrowError("The pair selection's epipolar threshold must be positive.");
}

std::vector<ScoredPair> ScoreImagePairs(const std::vector<cv::Mat>& grays,
                                        const std::vector<cv::Mat>& masks,
                                        const PairSelectionOptions& o) {
  o.Check();
  const int n = static_cast<int>(grays.size());
  if (!masks.empty() && static_cast<int>(masks.size()) != n) {
    ThrowError("The pair selection got ", masks.size(), " masks for ", n, " images.");
  }
  std::vector<std::vector<cv::Point2f>> points(n);
  std::vector<cv::Mat> descriptors(n);
  {
    Progress progress("sfm: features of small copies", n);
    cv::parallel_for_(cv::Range(0, n), [&](const cv::Range& range) {
      // Low contrast threshold: smooth skin gives few features at COLMAP's default.
      const cv::Ptr<cv::SIFT> sift = cv::SIFT::create(o.max_features, 3, 0.01, 10, 1.6);
      for (int i = range.start; i < range.end; ++i) {
        std::vector<cv::KeyPoint> keypoints;
        sift->detectAndCompute(grays[i], masks.empty() ? cv::noArray() : masks[i], keypoints,
                               descriptors[i]);
        for (const auto& k : keypoints) points[i].push_back(k.pt);
        progress.Tick();
      }
    });
    progress.Finish();
  }
  std::vector<ScoredPair> pairs;
  for (int a = 0; a < n; ++a) {
    for (int b = a + 1; b < n; ++b) pairs.push_back({a, b, 0});
  }
  Progress progress("sfm: scoring photo pairs", pairs.size());
  cv::parallel_for_(cv::Range(0, static_cast<int>(pairs.size())), [&](const cv::Range& range) {
    for (int k = range.start; k < range.end; ++k) {
      ScoredPair& p = pairs[k];
      const auto matches =
          sfm_internal::MutualRatioMatches(descriptors[p.a], descriptors[p.b], o.ratio);
      if (static_cast<int>(matches.size()) >= o.min_inliers) {
        std::vector<cv::Point2f> pa, pb;
        for (const auto& [i, j] : matches)
          pa.push_back(points[p.a][i]), pb.push_back(points[p.b][j]);
        // OpenCV's RANSAC draws from a generator of its own, seeded the same every call.
        std::vector<uchar> inlier;
        const cv::Mat f =
            cv::findFundamentalMat(pa, pb, cv::FM_RANSAC, o.epipolar_px, 0.999, inlier);
        if (!f.empty()) p.inliers = static_cast<int>(std::count(inlier.begin(), inlier.end(), 1));
      }
      progress.Tick();
    }
  });
  progress.Finish();
  return pairs;
}

std::vector<ScoredPair> SelectImagePairs(int num_images, const std::vector<ScoredPair>& scored,
                                         const PairSelectionOptions& o) {
  o.Check();
  std::vector<ScoredPair> order = scored;
  // Best first; ties by index, so the choice does not depend on the input's order.
  std::sort(order.begin(), order.end(), [](const ScoredPair& x, const ScoredPair& y) {
    if (x.inliers != y.inliers) return x.inliers > y.inliers;
    return std::make_pair(x.a, x.b) < std::make_pair(y.a, y.b);
  });
  std::vector<char> keep(order.size(), 0);
  std::vector<int> taken(num_images, 0);
  for (size_t k = 0; k < order.size(); ++k) {
    const ScoredPair& p = order[k];
    if (p.inliers < o.min_inliers) break;
    if (taken[p.a] < o.neighbours || taken[p.b] < o.neighbours) {
      keep[k] = 1;
      ++taken[p.a], ++taken[p.b];
    }
  }
  // Kruskal's maximum spanning tree over the pairs that share any verified match.
  sfm_internal::UnionFind trees(num_images);
  for (size_t k = 0; k < order.size(); ++k) {
    const ScoredPair& p = order[k];
    if (p.inliers <= 0) break;
    if (trees.Join(p.a, p.b)) keep[k] = 1;
  }
  std::vector<ScoredPair> out;
  for (size_t k = 0; k < order.size(); ++k) {
    if (keep[k]) out.push_back(order[k]);
  }
  std::sort(out.begin(), out.end(), [](const ScoredPair& x, const ScoredPair& y) {
    return std::make_pair(x.a, x.b) < std::make_pair(y.a, y.b);
  });
  return out;
}

}  // namespace facemvs
