#pragma once

#include <string>

namespace facemvs {

// Feeds BYTES to the reader TARGET names (colmap_text, colmap_binary, transforms, ply, obj,
// image, dense, exif); facemvs::Error is the expected answer to bad input.
void FeedFuzzInput(const std::string& target, const std::string& bytes);

}  // namespace facemvs
