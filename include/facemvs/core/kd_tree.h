// Exact k-nearest-neighbour search over 3D points (a k-d tree, Friedman, Bentley & Finkel,
// "An algorithm for finding best matches in logarithmic expected time", ACM TOMS 1977).
// OpenCV's FLANN allocates a heap and a bitset the size of the whole point set for every
// query, which made each query cost as much as the set is large. Build once; Nearest() is
// const and safe to call from many threads.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace facemvs {

class KdTree3 {
 public:
  // Copies the points.
  explicit KdTree3(const std::vector<Eigen::Vector3d>& points, int leaf_size = 12);

  // The k nearest points to p, nearest first, as indices and squared distances (fewer when
  // the set has fewer than k points). Ties are broken by the smaller index.
  void Nearest(const Eigen::Vector3d& p, int k, std::vector<int>* indices,
               std::vector<double>* squared_distances) const;

 private:
  struct Node {
    int begin = 0, end = 0;     // the node's points: order_[begin, end)
    int axis = -1;              // -1: a leaf
    double split = 0;           // left: coordinate <= split
    int left = -1, right = -1;  // children
  };
  static constexpr int kMaxDepth = 64;
  struct Item;  // a point and its index, partitioned while the tree is built
  static void Split(Item* items, Node* node);
  int Build(Item* items, int begin, int end, int depth, std::vector<Node>* nodes) const;
  int leaf_size_;
  std::vector<int> order_;               // tree order -> point index
  std::vector<Eigen::Vector3d> sorted_;  // the points in tree order: leaves are contiguous
  std::vector<Node> nodes_;
};

}  // namespace facemvs
