// Small order statistics shared by the modules.
#pragma once

#include <algorithm>
#include <vector>

namespace facemvs {

// The upper median (the element at size / 2 once sorted; 0 for none). Takes a copy to
// partially sort.
inline double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

}  // namespace facemvs
