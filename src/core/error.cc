#include "facemvs/core/error.h"

#include <cstdio>
#include <cstdlib>

namespace facemvs::internal {

void CheckFailed(const char* expr, const char* file, int line) {
  std::fprintf(stderr, "facemvs: internal error: check '%s' failed at %s:%d\n", expr, file, line);
  std::abort();
}

}  // namespace facemvs::internal
