// Photos as they come, screened before structure from motion: the same photo twice, a photo
// far blurrier than the rest of the capture, and photos stored sideways or upside down (a
// face found only in a turned copy; EXIF orientation is applied when photos are read).
#pragma once

#include <map>
#include <opencv2/core/mat.hpp>
#include <string>
#include <vector>

#include "facemvs/core/exif.h"
#include "facemvs/core/landmarks_io.h"

namespace facemvs {

class LandmarkDetector;

struct PhotoScreenOptions {
  // Two photos whose 64x48 grey thumbnails differ by less than this mean absolute value (of
  // 255) are one photo taken twice; the later name is dropped.
  double duplicate_max_difference = 1.0;
  // Sharpness (variance of the Laplacian at 800 px) below this fraction of the capture's
  // median: the photo is dropped as blurred. Hand-held captures vary by 2-3x; motion blur
  // or a missed focus is 10x and more.
  double blur_min_ratio = 0.15;
  // Photos with no face upright while others have one are tried turned by 90, 180 and 270
  // degrees; where only one turn shows a face, the photo is used turned.
  bool detect_orientation = true;
  int detector_size = 640;  // longer side the face detector sees
  void Check() const;
};

struct PhotoScreen {
  std::vector<std::string> kept;               // paths, in the given order
  std::map<std::string, int> rotation_deg;     // file name -> clockwise turn to upright
  std::map<std::string, std::string> dropped;  // file name -> why (one sentence)
  // Dropped photos that are another kept photo again at the same size: file name -> the
  // kept one's. Such a copy was taken from the same place and can take that camera.
  std::map<std::string, std::string> duplicate_of;
  std::map<std::string, double> sharpness;     // file name -> relative to the median
  // The face the orientation check found in each kept photo (upright, in the copy of
  // `size` the detector saw): 68 landmarks, for a first look at where the views stand.
  struct Face {
    Landmarks2D points;
    cv::Size size;
  };
  std::map<std::string, Face> faces;  // file name -> face
};

// `image` turned clockwise by 0, 90, 180 or 270 degrees.
cv::Mat TurnClockwise(const cv::Mat& image, int degrees);

// The lens's focal length all `photos` record in Exif (facemvs/core/exif.h). Unknown, with
// `note` saying why, when some record none or they record different ones (a zoom): one
// shared start would then be wrong for some.
ExifFocal CommonExifFocal(const std::vector<std::string>& photos, std::string* note);

// `detector` may be null (no orientation check).
PhotoScreen ScreenPhotos(const std::vector<std::string>& photos, const PhotoScreenOptions& options,
                         const LandmarkDetector* detector);

}  // namespace facemvs
