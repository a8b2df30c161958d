// Disjoint sets over 0..n-1, shared by the sfm module's track building and view grouping
// (private header).
#pragma once

#include <numeric>
#include <vector>

namespace facemvs::sfm_internal {

// Path halving; the smaller index stays the root, so roots (and anything ordered by them) do
// not depend on the order of the joins.
class UnionFind {
 public:
  explicit UnionFind(int n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), 0); }

  int Find(int i) {
    while (parent_[i] != i) i = parent_[i] = parent_[parent_[i]];
    return i;
  }

  // True when `a` and `b` were in different sets.
  bool Join(int a, int b) {
    a = Find(a), b = Find(b);
    if (a == b) return false;
    if (a < b) std::swap(a, b);
    parent_[a] = b;
    return true;
  }

 private:
  std::vector<int> parent_;
};

}  // namespace facemvs::sfm_internal
