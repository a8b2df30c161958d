// OpenCV's per-thread generator, cv::theRNG(), is what FLANN's randomised trees, GrabCut's
// k-means and cv::randn draw from; on a pool thread its state depends on what that thread ran
// before. Seeded for one scope, such a call gives the same result every run; restored after,
// the caller's own draws do not depend on the call.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>

namespace facemvs {

class ScopedRngSeed {
 public:
  explicit ScopedRngSeed(uint64_t seed) : caller_(cv::theRNG()) { Reseed(seed); }
  ~ScopedRngSeed() { cv::theRNG() = caller_; }
  ScopedRngSeed(const ScopedRngSeed&) = delete;
  ScopedRngSeed& operator=(const ScopedRngSeed&) = delete;

  // For a further call in the same scope that must start from a seed too.
  void Reseed(uint64_t seed) { cv::theRNG() = cv::RNG(seed); }

 private:
  cv::RNG caller_;
};

}  // namespace facemvs
