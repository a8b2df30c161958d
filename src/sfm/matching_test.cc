#include "matching.h"

#include <gtest/gtest.h>

#include <numeric>
#include <opencv2/core.hpp>

namespace facemvs {
namespace {

// FLANN's randomised k-d trees draw from OpenCV's per-thread generator, whose state depends on
// what the thread did before (which pairs a pool thread matched first). The matches must not.
TEST(Matching, SameMatchesWhateverTheThreadsGeneratorHeld) {
  cv::RNG rng(5);
  cv::Mat a(3000, 128, CV_32F), noise(3000, 128, CV_32F);
  rng.fill(a, cv::RNG::UNIFORM, 0.0, 1.0);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, 0.12);
  // b: a's rows in another order, moved by noise that leaves most true partners nearest but
  // not by far, so that an approximate search misses some of them.
  std::vector<int> order(a.rows);
  std::iota(order.begin(), order.end(), 0);
  cv::randShuffle(order, 1.0, &rng);
  cv::Mat b(a.size(), CV_32F);
  for (int i = 0; i < a.rows; ++i) b.row(i) = a.row(order[i]) + noise.row(i);
  cv::theRNG() = cv::RNG(1);
  const auto first = sfm_internal::MutualRatioMatches(a, b, 0.9);
  cv::theRNG() = cv::RNG(12345);
  cv::theRNG().next();
  const auto second = sfm_internal::MutualRatioMatches(a, b, 0.9);
  EXPECT_EQ(first, second);
  // Mostly the true partners.
  int right = 0;
  for (const auto& [qa, qb] : first) right += order[qb] == qa;
  EXPECT_GT(right, 1000);
  EXPECT_GT(right, 0.9 * first.size());
  // And the caller's generator is left as it was.
  cv::theRNG() = cv::RNG(77);
  const uint64_t expected = cv::RNG(77).next();
  sfm_internal::MutualRatioMatches(a, b, 0.9);
  EXPECT_EQ(cv::theRNG().next(), expected);
}

}  // namespace
}  // namespace facemvs
