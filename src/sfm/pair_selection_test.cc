#include "facemvs/sfm/pair_selection.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "expect_error.h"
#include "facemvs/core/error.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/synth/synth.h"
#include "union_find.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

bool Connected(int n, const std::vector<ScoredPair>& pairs) {
  sfm_internal::UnionFind sets(n);
  int components = n;
  for (const ScoredPair& p : pairs) components -= sets.Join(p.a, p.b);
  return components == 1;
}

// Each image keeps its best partners; an image whose scores all fall below min_inliers is
// still joined by the spanning tree, through its best pair.
TEST(PairSelection, KeepsBestPartnersAndJoinsWeakImages) {
  PairSelectionOptions o;
  o.neighbours = 1;
  o.min_inliers = 20;
  // 0-1 and 2-3 strongly linked, the two groups weakly; 4 only by a few matches.
  const std::vector<ScoredPair> scored = {{0, 1, 300}, {2, 3, 250}, {1, 2, 40}, {0, 2, 35},
                                          {0, 3, 30},  {1, 3, 10},  {3, 4, 9},  {2, 4, 5},
                                          {0, 4, 0},   {1, 4, 0}};
  const std::vector<ScoredPair> kept = SelectImagePairs(5, scored, o);
  std::vector<std::pair<int, int>> got;
  for (const auto& p : kept) got.emplace_back(p.a, p.b);
  const std::vector<std::pair<int, int>> want = {{0, 1}, {1, 2}, {2, 3}, {3, 4}};
  EXPECT_EQ(got, want);
  EXPECT_TRUE(Connected(5, kept));
  o.neighbours = 3;
  EXPECT_EQ(SelectImagePairs(5, scored, o).size(), 6u);  // the five >= 20, and 3-4 for the tree
  o.neighbours = 0;
  ExpectErrorContaining([&] { SelectImagePairs(5, scored, o); }, "at least one partner");
}

// 24 views of the built-in head over 180 degrees in front of its room: of the 276 pairs the
// selection keeps well under half, every view with its nearest two on each side, and no pair
// further apart than views can share surface.
TEST(PairSelection, RingOfViewsKeepsNeighbours) {
  const fs::path dir = fs::temp_directory_path() / "facemvs_pair_selection_ring";
  SynthOptions so;
  so.out_dir = dir.string();
  so.views = 24;
  so.width = 640, so.height = 480;
  so.calibration_views = 0;
  so.seed = 5;
  RunSynth(so, MakeBuiltinSubject());
  const SparseModel truth = ReadSparseModelText((dir / "sparse").string());
  std::vector<std::string> names;
  std::vector<Eigen::Vector3d> axes;
  for (const auto& [id, image] : truth.images) names.push_back(image.name);
  std::sort(names.begin(), names.end());
  std::vector<cv::Mat> grays;
  for (const std::string& name : names) {
    for (const auto& [id, image] : truth.images) {
      if (image.name == name) {
        axes.push_back(image.cam_from_world.rotation.inverse() * Eigen::Vector3d::UnitZ());
      }
    }
    cv::Mat gray;
    cv::cvtColor(ReadImage((dir / "images" / name).string()), gray, cv::COLOR_BGR2GRAY);
    grays.push_back(gray);
  }
  const int n = static_cast<int>(names.size());
  ASSERT_EQ(n, 24);
  PairSelectionOptions o;
  o.neighbours = 6;
  const std::vector<ScoredPair> scored = ScoreImagePairs(grays, {}, o);
  ASSERT_EQ(scored.size(), 276u);
  const std::vector<ScoredPair> kept = SelectImagePairs(n, scored, o);
  const auto angle = [&](int a, int b) {
    return std::acos(std::clamp(axes[a].dot(axes[b]), -1.0, 1.0)) * 180 / M_PI;
  };
  double widest = 0;
  for (const auto& p : kept) widest = std::max(widest, angle(p.a, p.b));
  int near_missed = 0;
  for (int a = 0; a < n; ++a) {
    std::vector<int> others;
    for (int b = 0; b < n; ++b) {
      if (b != a) others.push_back(b);
    }
    std::sort(others.begin(), others.end(),
              [&](int x, int y) { return angle(a, x) < angle(a, y); });
    for (int k = 0; k < 4; ++k) {
      const int b = others[k];
      const bool found = std::any_of(kept.begin(), kept.end(), [&](const ScoredPair& p) {
        return (p.a == std::min(a, b)) && (p.b == std::max(a, b));
      });
      near_missed += !found;
    }
  }
  std::printf(
      "24 views: %zu of 276 pairs kept, widest %.1f deg apart; %d of the 96 nearest-four "
      "links missed\n",
      kept.size(), widest, near_missed);
  EXPECT_LT(kept.size(), 276u / 2);
  EXPECT_EQ(near_missed, 0);
  EXPECT_LE(widest, 90);
  EXPECT_TRUE(Connected(n, kept));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
