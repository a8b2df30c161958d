#include "facemvs/sfm/intake.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <set>

#include "facemvs/core/error.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/face/landmarks.h"

namespace facemvs {
namespace {

namespace fs = std::filesystem;

cv::Mat Shrunk(const cv::Mat& image, int long_side) {
  const double s = std::min(1.0, static_cast<double>(long_side) / std::max(image.cols, image.rows));
  if (s >= 1) return image;
  cv::Mat out;
  cv::resize(image, out, cv::Size(), s, s, cv::INTER_AREA);
  return out;
}

double Sharpness(const cv::Mat& bgr) {
  cv::Mat grey, laplacian;
  cv::cvtColor(Shrunk(bgr, 800), grey, cv::COLOR_BGR2GRAY);
  cv::Laplacian(grey, laplacian, CV_32F);
  cv::Scalar mean, stddev;
  cv::meanStdDev(laplacian, mean, stddev);
  return stddev[0] * stddev[0];
}

cv::Mat Thumbnail(const cv::Mat& bgr) {
  cv::Mat grey, small;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  cv::resize(grey, small, cv::Size(64, 48), 0, 0, cv::INTER_AREA);
  small.convertTo(small, CV_32F);
  return small;
}

}  // namespace

cv::Mat TurnClockwise(const cv::Mat& image, int degrees) {
  if (degrees == 0) return image;
  cv::Mat out;
  cv::rotate(image, out,
             degrees == 90    ? cv::ROTATE_90_CLOCKWISE
             : degrees == 180 ? cv::ROTATE_180
                              : cv::ROTATE_90_COUNTERCLOCKWISE);
  return out;
}

void PhotoScreenOptions::Check() const {
  if (!(duplicate_max_difference >= 0)) ThrowError("The duplicate threshold must be >= 0.");
  if (!(blur_min_ratio >= 0 && blur_min_ratio < 1)) ThrowError("The blur ratio must be in [0, 1).");
  if (detector_size < 160) ThrowError("The face detector needs photos of at least 160 px.");
}

ExifFocal CommonExifFocal(const std::vector<std::string>& photos, std::string* note) {
  size_t with = 0;
  std::set<long> tenths;  // distinct 35 mm equivalents, 0.1 mm
  ExifFocal common;
  for (const std::string& photo : photos) {
    const ExifFocal f = ReadExifFocal(photo);
    if (!f.Known()) continue;
    ++with;
    tenths.insert(std::lround(f.focal_35mm * 10));
    common = f;
  }
  if (with == 0) {
    *note = "the photos record no focal length";
  } else if (with < photos.size()) {
    *note = StrCat(photos.size() - with, " of ", photos.size(),
                   " photos record no focal length; none used");
  } else if (tenths.size() > 1) {
    *note =
        StrCat("the photos record ", tenths.size(), " different focal lengths (a zoom); none used");
  } else {
    *note = StrCat("Exif: ", common.focal_35mm, " mm (35 mm equivalent)");
    return common;
  }
  return {};
}

PhotoScreen ScreenPhotos(const std::vector<std::string>& photos, const PhotoScreenOptions& o,
                         const LandmarkDetector* detector) {
  o.Check();
  struct Info {
    std::string path, name;
    cv::Size size;
    cv::Mat thumbnail;
    double sharpness = 0;
    cv::Mat small;  // what the face detector sees
  };
  std::vector<Info> infos;
  for (const std::string& path : photos) {
    const cv::Mat image = ReadImage(path);
    Info info{path, fs::path(path).filename().string(), image.size(), Thumbnail(image),
              Sharpness(image), Shrunk(image, o.detector_size)};
    infos.push_back(std::move(info));
  }
  PhotoScreen screen;
  std::vector<double> sharpness;
  for (const Info& i : infos) sharpness.push_back(i.sharpness);
  std::nth_element(sharpness.begin(), sharpness.begin() + sharpness.size() / 2, sharpness.end());
  const double median = sharpness.empty() ? 0 : sharpness[sharpness.size() / 2];
  std::vector<const Info*> kept;
  for (size_t k = 0; k < infos.size(); ++k) {
    const Info& info = infos[k];
    const double relative = median > 0 ? info.sharpness / median : 1;
    screen.sharpness[info.name] = relative;
    // Blur first: a blurred retake of a view is left out as blurred, never its sharp twin.
    if (infos.size() >= 3 && relative < o.blur_min_ratio) {
      char text[160];
      std::snprintf(text, sizeof(text), "blurred (sharpness %.1f %% of the capture's median)",
                    100 * relative);
      screen.dropped[info.name] = text;
      continue;
    }
    for (const Info* earlier : kept) {
      if (cv::norm(earlier->thumbnail, info.thumbnail, cv::NORM_L1) / info.thumbnail.total() <
          o.duplicate_max_difference) {
        // A copy at the same size was taken from the same place: it can take that camera.
        // A resized copy is only left out.
        if (earlier->size == info.size) {
          screen.duplicate_of[info.name] = earlier->name;
          screen.dropped[info.name] = "the same photo as '" + earlier->name + "'";
        } else {
          screen.dropped[info.name] = StrCat("the same photo as '", earlier->name, "' at ",
                                             info.size.width, "x", info.size.height, " px");
        }
        break;
      }
    }
    if (screen.dropped.count(info.name)) continue;
    kept.push_back(&info);
  }
  // Orientation: only in a capture of a face, only for photos without an upright face.
  if (o.detect_orientation && detector) {
    std::vector<const Info*> faceless;
    for (const Info* info : kept) {
      const std::vector<FaceDetection> faces = detector->Detect(info->small);
      if (faces.empty()) {
        faceless.push_back(info);
      } else {
        screen.faces[info->name] = {faces[0].points, info->small.size()};
      }
    }
    if (!faceless.empty() && faceless.size() * 2 <= kept.size()) {
      for (const Info* info : faceless) {
        std::vector<int> turns;
        PhotoScreen::Face turned;
        for (int deg : {90, 180, 270}) {
          const cv::Mat copy = TurnClockwise(info->small, deg);
          const std::vector<FaceDetection> faces = detector->Detect(copy);
          if (faces.empty()) continue;
          turns.push_back(deg);
          turned = {faces[0].points, copy.size()};
        }
        if (turns.size() == 1) {
          screen.rotation_deg[info->name] = turns[0];
          screen.faces[info->name] = turned;
        }
      }
    }
  }
  for (const Info* info : kept) screen.kept.push_back(info->path);
  for (const auto& [name, why] : screen.dropped) {
    if (const auto twin = screen.duplicate_of.find(name); twin != screen.duplicate_of.end()) {
      LogWarning("sfm: '", name, "' is ", why, ": it is used once, and takes the camera of '",
                 twin->second, "' if that registers.");
    } else {
      LogWarning("sfm: '", name, "' is left out: ", why, ".");
    }
  }
  for (const auto& [name, deg] : screen.rotation_deg) {
    LogWarning("sfm: '", name, "' is stored turned (a face appears only when it is turned ", deg,
               " degrees clockwise); it is used turned.");
  }
  return screen;
}

}  // namespace facemvs
