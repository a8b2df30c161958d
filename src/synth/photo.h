// Private to synth: turning a render into a photo. Shading of the surface buffers under a
// room's lights (wrap diffuse for skin's subsurface look, a Blinn-Phong lobe normalised for
// energy, Schlick's Fresnel; Jensen et al. 2001 and Weyrich et al. 2006 on skin's two
// layers), then the camera: exposure, white balance, vignetting, defocus, shot and read
// noise, 8 bits, JPEG.
#pragma once

#include <opencv2/core/mat.hpp>
#include <random>
#include <string>

#include "facemvs/core/camera.h"
#include "facemvs/core/rigid.h"
#include "facemvs/render/ray_caster.h"
#include "facemvs/render/renderer.h"
#include "facemvs/synth/synth.h"

namespace facemvs::synth_internal {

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

// The camera's processing chain applied to a linear image in [0, 1].
DevelopedPhoto DevelopPhoto(const SynthOptions& options, cv::Mat image, std::mt19937& rng);

// The subject's pose in the world for one shot: a small rigid motion (identity without
// motion), sized so that the head moves about options.realism.motion_px pixels.
Rigid3d SubjectMotion(const SynthOptions& options, const Camera& camera,
                      const Eigen::Vector3d& head_center, std::mt19937& rng);

}  // namespace facemvs::synth_internal
