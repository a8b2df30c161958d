// The libFuzzer entry point of one target: FACEMVS_FUZZ_TARGET names its reader, so that this
// small file is all that is compiled per target.
#include <cstddef>
#include <cstdint>
#include <string>

#include "facemvs/core/error.h"
#include "fuzz_targets.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    facemvs::FeedFuzzInput(FACEMVS_FUZZ_TARGET,
                           std::string(reinterpret_cast<const char*>(data), size));
  } catch (const facemvs::Error&) {
    // Refused with a message: the right answer.
  }
  return 0;
}
