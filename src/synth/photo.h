// Private to synth: turning a render into a photo. Shading of the surface buffers under a
// room's lights (wrap diffuse for skin's subsurface look, a Blinn-Phong lobe normalised for
// energy, Schlick's Fresnel; Jensen et al. 2001 and Weyrich et al. 2006 on skin's two
// layers), then the camera: exposure, white balance, vignetting, defocus, shot and read
// noise, 8 bits, JPEG.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <opencv2/core/mat.hpp>
#include <random>
#include <string>

#include "facemvs/core/camera.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/rigid.h"
#include "facemvs/render/ray_caster.h"
#include "facemvs/render/renderer.h"
#include "facemvs/synth/synth.h"

namespace facemvs::synth_internal {

namespace fs = std::filesystem;

// Colour (CV_32FC3 BGR, linear) of every pixel the render covers; 0 elsewhere. `shadows`
// (optional) casts the key light's shadows. Lights are fixed in the subject's frame.
cv::Mat ShadePhoto(const SynthOptions& options, const RenderResult& surface, const Camera& camera,
                   const Rigid3d& cam_from_subject, const RayCaster* shadows);

struct DevelopedPhoto {
  std::string bytes;      // the encoded file
  std::string extension;  // ".png" or ".jpg"
  int jpeg_quality = 0;
  double defocus_px = 0;
  double gain[3] = {1, 1, 1};  // exposure x white balance, B G R
};

// The camera's processing chain applied to a linear image in [0, 1], up to 8 bits (BGR);
// `out` gets the draws (bytes and extension stay empty).
cv::Mat DevelopImage(const SynthOptions& options, cv::Mat image, std::mt19937& rng,
                     DevelopedPhoto* out);
// ... and encoded as the photo file.
DevelopedPhoto DevelopPhoto(const SynthOptions& options, cv::Mat image, std::mt19937& rng);

// The subject's pose in the world for one shot: a small rigid motion (identity without
// motion), sized so that the head moves about options.realism.motion_px pixels.
Rigid3d SubjectMotion(const SynthOptions& options, const Camera& camera,
                      const Eigen::Vector3d& head_center, std::mt19937& rng);

// The capture's lens (pinhole, or OpenCV with k1, k2).
Camera MakeCamera(const SynthOptions& options);

// Background seen along a ray: plain, or a textured sphere of radius 2.5 m around the head
// (a still room: consistent across views, as a real background is).
Eigen::Vector3f BackgroundColor(const SynthOptions& options, const Eigen::Vector3d& origin,
                                const Eigen::Vector3d& dir, const Eigen::Vector3d& center);
// Where that sphere is hit along the ray.
Eigen::Vector3d BackgroundPoint(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                                const Eigen::Vector3d& center);
// The background into every pixel of `color` (CV_32FC3 BGR) that `mask` leaves empty.
void FillBackground(const SynthOptions& options, const Camera& camera,
                    const Rigid3d& cam_from_world, const cv::Mat& mask,
                    const Eigen::Vector3d& head_center, cv::Mat* color);
constexpr double kBackgroundRadius = 2.5;

// What truth/truth.json says of every capture: units, axes, the lens, options, the subject.
nlohmann::json TruthJson(const SynthOptions& options, const Camera& camera,
                         const SynthSubject& subject);
constexpr double kDegToRad = M_PI / 180.0;

// The staging folder beside the output; removed unless the run finishes.
class StagingDir {
 public:
  explicit StagingDir(const std::string& out) : out_(fs::absolute(out).lexically_normal()) {
    if (out_.filename().empty()) out_ = out_.parent_path();
    std::error_code ec;
    if (fs::exists(out_, ec) && !fs::is_directory(out_, ec)) {
      ThrowError("Output '", out_.string(), "' exists and is not a folder; choose another --out.");
    }
    if (fs::is_directory(out_, ec) && !fs::is_empty(out_, ec) &&
        !fs::exists(out_ / "truth" / "truth.json", ec)) {
      ThrowError("Output folder '", out_.string(),
                 "' is not empty and not an earlier synth capture; choose a new or empty folder.");
    }
    const fs::path parent = out_.parent_path();
    if (!fs::is_directory(parent, ec)) CreateDirs(parent.string());
    staging_ = parent / (out_.filename().string() + ".partial-" + std::to_string(::getpid()));
    fs::remove_all(staging_, ec);
    if (!fs::create_directory(staging_, ec) || ::access(staging_.c_str(), W_OK) != 0) {
      ThrowError("Cannot write into '", parent.string(),
                 "' (permission denied or read-only); choose a writable --out.");
    }
  }
  ~StagingDir() {
    if (!committed_) {
      std::error_code ec;
      fs::remove_all(staging_, ec);
    }
  }
  std::string Path(const std::string& rel) const { return (staging_ / rel).string(); }
  void Commit() {
    std::error_code ec;
    if (fs::exists(out_, ec)) fs::remove_all(out_, ec);
    fs::rename(staging_, out_, ec);
    if (ec) ThrowError("Cannot move the capture into '", out_.string(), "': ", ec.message(), ".");
    committed_ = true;
  }

 private:
  fs::path out_, staging_;
  bool committed_ = false;
};

}  // namespace facemvs::synth_internal
