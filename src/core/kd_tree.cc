#include "facemvs/core/kd_tree.h"

#include <algorithm>
#include <numeric>
#include <opencv2/core.hpp>
#include <utility>

namespace facemvs {

struct KdTree3::Item {
  Eigen::Vector3d point;
  int index;
};

// The points are partitioned in place with their indices beside them (contiguous, so the
// median searches stream through memory); the two halves of a large set are built on two
// threads. Either way the splits, and so the tree and every answer, are the same.
KdTree3::KdTree3(const std::vector<Eigen::Vector3d>& points, int leaf_size)
    : leaf_size_(std::max(1, leaf_size)), order_(points.size()), sorted_(points.size()) {
  std::vector<Item> items(points.size());
  for (size_t i = 0; i < points.size(); ++i) items[i] = {points[i], static_cast<int>(i)};
  if (!items.empty()) {
    constexpr int kParallelFrom = 100000;
    const int n = static_cast<int>(items.size());
    std::vector<Node> halves[2];
    Node root{0, n};
    if (n >= kParallelFrom && n > leaf_size_) {
      Split(items.data(), &root);
      const int ranges[2][2] = {{root.begin, (root.begin + root.end) / 2},
                                {(root.begin + root.end) / 2, root.end}};
      cv::parallel_for_(cv::Range(0, 2), [&](const cv::Range& r) {
        for (int h = r.start; h < r.end; ++h) {
          halves[h].reserve(2 * (ranges[h][1] - ranges[h][0]) / leaf_size_ + 1);
          Build(items.data(), ranges[h][0], ranges[h][1], 1, &halves[h]);
        }
      });
      nodes_.reserve(1 + halves[0].size() + halves[1].size());
      nodes_.push_back(root);
      nodes_[0].left = 1;
      nodes_[0].right = 1 + static_cast<int>(halves[0].size());
      for (int h = 0; h < 2; ++h) {
        const int offset = static_cast<int>(nodes_.size());
        for (Node node : halves[h]) {
          if (node.axis >= 0) node.left += offset, node.right += offset;
          nodes_.push_back(node);
        }
      }
    } else {
      nodes_.reserve(2 * items.size() / leaf_size_ + 1);
      Build(items.data(), 0, n, 0, &nodes_);
    }
  }
  for (size_t i = 0; i < items.size(); ++i) {
    order_[i] = items[i].index;
    sorted_[i] = items[i].point;
  }
}

// Splits the node's items at the median of their widest extent (the node becomes inner).
void KdTree3::Split(Item* items, Node* node) {
  Eigen::Vector3d lo = items[node->begin].point, hi = lo;
  for (int i = node->begin + 1; i < node->end; ++i) {
    lo = lo.cwiseMin(items[i].point);
    hi = hi.cwiseMax(items[i].point);
  }
  int axis = 0;
  (hi - lo).maxCoeff(&axis);
  const int mid = node->begin + (node->end - node->begin) / 2;
  std::nth_element(items + node->begin, items + mid, items + node->end,
                   [axis](const Item& a, const Item& b) { return a.point[axis] < b.point[axis]; });
  node->axis = axis;
  node->split = items[mid].point[axis];
}

// The subtree of items [begin, end) appended to `nodes` in pre-order; returns its root's
// position there.
int KdTree3::Build(Item* items, int begin, int end, int depth, std::vector<Node>* nodes) const {
  const int id = static_cast<int>(nodes->size());
  nodes->push_back({begin, end});
  if (end - begin <= leaf_size_ || depth == kMaxDepth) return id;
  Node node{begin, end};
  Split(items, &node);
  const int mid = begin + (end - begin) / 2;
  node.left = Build(items, begin, mid, depth + 1, nodes);
  node.right = Build(items, mid, end, depth + 1, nodes);
  (*nodes)[id] = node;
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
