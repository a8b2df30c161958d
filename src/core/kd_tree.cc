#include "facemvs/core/kd_tree.h"

#include <algorithm>
#include <numeric>
#include <utility>

namespace facemvs {

KdTree3::KdTree3(const std::vector<Eigen::Vector3d>& points, int leaf_size)
    : leaf_size_(std::max(1, leaf_size)), order_(points.size()), sorted_(points) {
  std::iota(order_.begin(), order_.end(), 0);
  nodes_.reserve(2 * points.size() / leaf_size_ + 1);
  if (!points.empty()) Build(0, static_cast<int>(points.size()), 0);
  for (size_t i = 0; i < order_.size(); ++i) sorted_[i] = points[order_[i]];
}

// sorted_ is still in the input order while the tree is built.
int KdTree3::Build(int begin, int end, int depth) {
  const int id = static_cast<int>(nodes_.size());
  nodes_.push_back({begin, end});
  if (end - begin <= leaf_size_ || depth == kMaxDepth) return id;
  // Split at the median of the widest extent.
  Eigen::Vector3d lo = sorted_[order_[begin]], hi = lo;
  for (int i = begin + 1; i < end; ++i) {
    lo = lo.cwiseMin(sorted_[order_[i]]);
    hi = hi.cwiseMax(sorted_[order_[i]]);
  }
  int axis = 0;
  (hi - lo).maxCoeff(&axis);
  const int mid = begin + (end - begin) / 2;
  std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
                   [&](int a, int b) { return sorted_[a][axis] < sorted_[b][axis]; });
  const double split = sorted_[order_[mid]][axis];
  const int left = Build(begin, mid, depth + 1);
  const int right = Build(mid, end, depth + 1);
  Node& node = nodes_[id];
  node.axis = axis;
  node.split = split;
  node.left = left;
  node.right = right;
  return id;
}

void KdTree3::Nearest(const Eigen::Vector3d& p, int k, std::vector<int>* indices,
                      std::vector<double>* squared_distances) const {
  // The best so far in the outputs, sorted by (distance, index); worst last.
  std::vector<int>& best = *indices;
  std::vector<double>& best_sq = *squared_distances;
  best.clear();
  best_sq.clear();
  if (nodes_.empty() || k <= 0) return;
  double worst = 1e300;  // the k-th best distance, once there are k
  // Depth-first, nearer child first; a far child is visited only if the splitting plane is
  // no farther than the k-th best (equal: a tie with a smaller index may lie beyond it).
  // A node at depth d leaves at most d far sides on the stack, and d < kMaxDepth.
  // Each entry: a node, the squared distance from p to the node's cell (Arya & Mount's
  // incremental bound) and its per-axis offsets.
  struct Entry {
    int node;
    double bound;
    Eigen::Vector3d offset;
  };
  Entry stack[kMaxDepth + 1];
  int top = 0;
  stack[top++] = {0, 0.0, Eigen::Vector3d::Zero()};
  while (top > 0) {
    const Entry entry = stack[--top];
    if (entry.bound > worst) continue;
    const Node& node = nodes_[entry.node];
    if (node.axis < 0) {
      for (int i = node.begin; i < node.end; ++i) {
        const double sq = (sorted_[i] - p).squaredNorm();
        const int index = order_[i];
        // Whether the j-th best comes after the candidate.
        const auto after = [&](int j) {
          return best_sq[j] > sq || (best_sq[j] == sq && best[j] > index);
        };
        const int n = static_cast<int>(best.size());
        if (n == k && !after(n - 1)) continue;
        if (n < k) best.push_back(0), best_sq.push_back(0);
        int j = static_cast<int>(best.size()) - 1;
        for (; j > 0 && after(j - 1); --j) {
          best[j] = best[j - 1];
          best_sq[j] = best_sq[j - 1];
        }
        best[j] = index;
        best_sq[j] = sq;
        if (static_cast<int>(best.size()) == k) worst = best_sq[k - 1];
      }
      continue;
    }
    const double d = p[node.axis] - node.split;
    const int near = d <= 0 ? node.left : node.right;
    const int far = d <= 0 ? node.right : node.left;
    Entry beyond = {far, entry.bound, entry.offset};
    beyond.bound += d * d - entry.offset[node.axis] * entry.offset[node.axis];
    beyond.offset[node.axis] = d;
    stack[top++] = beyond;  // popped after the near side
    stack[top++] = {near, entry.bound, entry.offset};
  }
}

}  // namespace facemvs
