#include "facemvs/core/rng.h"

#include <gtest/gtest.h>

#include <stdexcept>

namespace facemvs {
namespace {

std::vector<uint32_t> Draws(cv::RNG& rng) {
  std::vector<uint32_t> out;
  for (int i = 0; i < 5; ++i) out.push_back(rng.next());
  return out;
}

TEST(ScopedRngSeed, SeedsTheThreadsGeneratorAndRestoresIt) {
  cv::theRNG() = cv::RNG(12345);
  Draws(cv::theRNG());  // the caller has drawn some already
  const uint64_t caller_state = cv::theRNG().state;
  cv::RNG expected(0x5eed);
  const std::vector<uint32_t> seeded = Draws(expected);
  {
    ScopedRngSeed seed(0x5eed);
    EXPECT_EQ(Draws(cv::theRNG()), seeded);
    seed.Reseed(0x5eed);
    EXPECT_EQ(Draws(cv::theRNG()), seeded);
  }
  EXPECT_EQ(cv::theRNG().state, caller_state);
  // Also when the call throws.
  try {
    ScopedRngSeed seed(7);
    Draws(cv::theRNG());
    throw std::runtime_error("failed");
  } catch (const std::runtime_error&) {
  }
  EXPECT_EQ(cv::theRNG().state, caller_state);
}

}  // namespace
}  // namespace facemvs
