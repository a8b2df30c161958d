// The lens's focal length from a photo's Exif block (JEITA CP-3451 "Exif 2.3"): phones and
// cameras record it, and a structure from motion that starts from it verifies its image pairs
// with the essential matrix instead of guessing the field of view. Photos re-encoded into the
// workspace lose the block, so it is read from the originals.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace facemvs {

struct ExifFocal {
  double focal_mm = 0;      // FocalLength (0x920A); 0: not recorded
  double focal_35mm = 0;    // FocalLengthIn35mmFilm (0xA405); 0: not recorded
  std::string make, model;  // Make (0x010F), Model (0x0110)
  bool Known() const { return focal_35mm > 0; }
  // Pixels for a w x h image: the 35 mm equivalent gives the same diagonal field of view on a
  // 36 x 24 mm frame (CIPA DC-008), so it holds for any aspect, size and 90-degree turn.
  double FocalPixels(int width, int height) const;
};

// Reads the focal length from a JPEG's APP1 Exif segment. Photos without one, other formats
// and malformed blocks give an empty ExifFocal: the tag is a hint, never a reason to refuse.
ExifFocal ReadExifFocal(const std::string& path);
ExifFocal ParseExifFocal(const std::vector<uint8_t>& jpeg);

// `jpeg` with an APP1 Exif segment holding `focal` inserted after its SOI marker (written by
// phones' cameras; used by synth). Throws facemvs::Error when `jpeg` is not a JPEG.
std::vector<uint8_t> AddExifFocal(const std::vector<uint8_t>& jpeg, const ExifFocal& focal);

}  // namespace facemvs
