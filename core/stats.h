// Small statistics over samples, shared by the stages' summaries.
#pragma once

#include <algorithm>
#include <vector>

namespace mgps {

// The median of the values: the element at n / 2 in sorted order (the upper of the two middle
// ones of an even count, so always one of the values); `if_empty` when there are none.
inline double UpperMedian(std::vector<double> values, double if_empty = 0) {
  if (values.empty()) return if_empty;
  std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
  return values[values.size() / 2];
}

}  // namespace mgps
