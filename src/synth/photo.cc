#include "photo.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "facemvs/core/error.h"
#include "facemvs/core/exif.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/rng.h"
#include "noise.h"

namespace facemvs::synth_internal {
namespace {

struct Light {
  Eigen::Vector3f direction;  // towards the light, unit
  Eigen::Vector3f color;      // B G R radiance
  bool shadowed;
};

std::vector<Light> Lights(const SynthOptions& o) {
  const Eigen::Vector3f key = o.lighting.light_direction_in_world.normalized().cast<float>();
  if (!o.realism.environment) {
    return {{key, Eigen::Vector3f::Constant(static_cast<float>(o.lighting.diffuse)), false}};
  }
  // A room: a warm key lamp that casts shadows, a neutral fill, the ceiling, a cool window.
  return {{key, Eigen::Vector3f(0.52f, 0.55f, 0.58f), true},
          {Eigen::Vector3f(-0.7f, 0.1f, 0.7f).normalized(), Eigen::Vector3f::Constant(0.17f), false},
          {Eigen::Vector3f(0.1f, 1.0f, 0.2f).normalized(), Eigen::Vector3f::Constant(0.2f), false},
          {Eigen::Vector3f(-0.9f, 0.35f, -0.1f).normalized(), Eigen::Vector3f(0.27f, 0.25f, 0.22f),
           false}};
}

}  // namespace

cv::Mat ShadePhoto(const SynthOptions& o, const RenderResult& surface, const Camera& camera,
                   const Rigid3d& cam_from_subject, const RayCaster* shadows) {
  FACEMVS_CHECK(!surface.albedo.empty() && !surface.normal.empty());
  const PhotoRealism& r = o.realism;
  const std::vector<Light> lights = Lights(o);
  const Rigid3d subject_from_cam = cam_from_subject.Inverse();
  const Eigen::Matrix3f rotation = subject_from_cam.rotation.toRotationMatrix().cast<float>();
  const Eigen::Vector3f eye = subject_from_cam.translation.cast<float>();
  // Wrap widths, B G R: red light travels furthest under the skin.
  const Eigen::Vector3f wrap = static_cast<float>(r.subsurface) * Eigen::Vector3f(0.35f, 0.55f, 1.0f);
  cv::Mat out(surface.albedo.size(), CV_32FC3, cv::Scalar::all(0));
  cv::parallel_for_(cv::Range(0, out.rows), [&](const cv::Range& range) {
    for (int y = range.start; y < range.end; ++y) {
      for (int x = 0; x < out.cols; ++x) {
        const float depth = surface.depth.at<float>(y, x);
        if (depth <= 0) continue;
        const cv::Vec3f a = surface.albedo.at<cv::Vec3f>(y, x);
        const cv::Vec3f nv = surface.normal.at<cv::Vec3f>(y, x);
        const Eigen::Vector3f albedo(a[0], a[1], a[2]), n(nv[0], nv[1], nv[2]);
        const Eigen::Vector2d ray = camera.CamFromImg({x + 0.5, y + 0.5});
        const Eigen::Vector3f p =
            rotation * (depth * Eigen::Vector3f(static_cast<float>(ray.x()), static_cast<float>(ray.y()), 1)) +
            eye;
        const Eigen::Vector3f v = (eye - p).normalized();
        Eigen::Vector3f diffuse = Eigen::Vector3f::Zero(), specular = Eigen::Vector3f::Zero();
        if (r.environment) {
          // The sky and the room's walls: more from above.
          diffuse += Eigen::Vector3f::Constant(0.16f * (0.75f + 0.25f * n.y()));
        } else {
          diffuse += Eigen::Vector3f::Constant(static_cast<float>(o.lighting.ambient));
        }
        // Roughness map: pores and oilier patches, a few millimetres across.
        float roughness = static_cast<float>(r.roughness);
        if (r.specular > 0 && r.roughness_variation > 0) {
          roughness *= 1 + static_cast<float>(r.roughness_variation) *
                               (2 * Fbm(p, 250.0f, 3, o.seed + 7001u) - 1);
        }
        roughness = std::clamp(roughness, 0.08f, 1.0f);
        const float shininess = 2 / (roughness * roughness) - 2;
        for (const Light& light : lights) {
          const float cosine = n.dot(light.direction);
          if (cosine <= -wrap.maxCoeff()) continue;
          if (light.shadowed && shadows && cosine > 0 &&
              shadows->Occluded(p + 1e-4f * n, light.direction, 1e-4f, 10.0f)) {
            continue;
          }
          for (int c = 0; c < 3; ++c) {
            diffuse[c] += light.color[c] * std::max(0.0f, (cosine + wrap[c]) / (1 + wrap[c]));
          }
          if (r.specular > 0 && cosine > 0) {
            const Eigen::Vector3f h = (light.direction + v).normalized();
            const float nh = std::max(0.0f, n.dot(h));
            // Schlick's Fresnel relative to normal incidence (skin: F0 = 0.028), capped.
            const float fresnel =
                std::min(5.0f, 1 + 34.7f * std::pow(1 - std::max(0.0f, v.dot(h)), 5.0f));
            const float lobe = (shininess + 8) / (8 * static_cast<float>(M_PI)) *
                               std::pow(nh, shininess) * cosine;
            specular += static_cast<float>(r.specular) * fresnel * lobe * light.color;
          }
        }
        const Eigen::Vector3f color = albedo.cwiseProduct(diffuse) + specular;
        out.at<cv::Vec3f>(y, x) = cv::Vec3f(color.x(), color.y(), color.z());
      }
    }
  });
  return out;
}

cv::Mat DevelopImage(const SynthOptions& o, cv::Mat image, std::mt19937& rng, DevelopedPhoto* out) {
  const PhotoRealism& r = o.realism;
  std::uniform_real_distribution<double> unit(0, 1);
  DevelopedPhoto& d = *out;
  // Exposure and white balance: one gain per channel.
  // (No draws for effects that are off: plain captures stay as earlier versions made them.)
  const double exposure = o.exposure_jitter > 0 ? 1 + o.exposure_jitter * (2 * unit(rng) - 1) : 1;
  for (double& g : d.gain) {
    g = exposure * (r.white_balance_jitter > 0 ? 1 + r.white_balance_jitter * (2 * unit(rng) - 1) : 1);
  }
  // The lens: defocus (or the fixed blur of --blur), then vignetting.
  d.defocus_px = o.blur_sigma;
  if (r.defocus_max_px > 0) d.defocus_px = 0.25 + (r.defocus_max_px - 0.25) * unit(rng);
  if (d.defocus_px > 0) cv::GaussianBlur(image, image, cv::Size(0, 0), d.defocus_px);
  if (r.vignetting > 0) {
    const double cx = 0.5 * image.cols, cy = 0.5 * image.rows, corner2 = cx * cx + cy * cy;
    for (int y = 0; y < image.rows; ++y) {
      cv::Vec3f* row = image.ptr<cv::Vec3f>(y);
      for (int x = 0; x < image.cols; ++x) {
        const double r2 = ((x + 0.5 - cx) * (x + 0.5 - cx) + (y + 0.5 - cy) * (y + 0.5 - cy)) / corner2;
        row[x] *= static_cast<float>(1 - r.vignetting * r2 * r2 * 0.5 - r.vignetting * r2 * 0.5);
      }
    }
  }
  std::vector<cv::Mat> channels;
  cv::split(image, channels);
  for (int c = 0; c < 3; ++c) channels[c] *= d.gain[c];
  cv::merge(channels, image);
  // The sensor: shot noise grows with the signal, read noise does not.
  if (o.noise_sigma > 0 || r.shot_noise > 0) {
    cv::Mat gauss(image.size(), image.type());
    {
      ScopedRngSeed seeded(rng());
      cv::randn(gauss, cv::Scalar::all(0), cv::Scalar::all(1));
    }
    cv::Mat signal, variance;
    cv::threshold(image, signal, 0, 0, cv::THRESH_TOZERO);
    // Scalar::all: a bare double on a multi-channel MatExpr is deprecated (OpenCV 16739).
    variance = signal * r.shot_noise + cv::Scalar::all(o.noise_sigma * o.noise_sigma);
    cv::sqrt(variance, variance);
    image += gauss.mul(variance);
  }
  return ToByte(image);
}

DevelopedPhoto DevelopPhoto(const SynthOptions& o, cv::Mat image, std::mt19937& rng) {
  const PhotoRealism& r = o.realism;
  std::uniform_real_distribution<double> unit(0, 1);
  DevelopedPhoto d;
  const cv::Mat bytes8 = DevelopImage(o, image, rng, &d);
  std::vector<uchar> buffer;
  if (r.jpeg_quality_min > 0) {
    d.jpeg_quality = r.jpeg_quality_min +
                     static_cast<int>(unit(rng) * (r.jpeg_quality_max - r.jpeg_quality_min + 1));
    d.jpeg_quality = std::min(d.jpeg_quality, r.jpeg_quality_max);
    cv::imencode(".jpg", bytes8, buffer, {cv::IMWRITE_JPEG_QUALITY, d.jpeg_quality});
    d.extension = ".jpg";
    if (r.exif_focal) {
      const double focal_px = 0.5 * o.width / std::tan(0.5 * o.hfov_deg * M_PI / 180);
      ExifFocal f;
      f.focal_35mm = std::round(focal_px * std::hypot(36.0, 24.0) / std::hypot(o.width, o.height));
      f.focal_mm = f.focal_35mm / 6.0;  // a phone's sensor, 1/6 of a 35 mm frame's diagonal
      f.make = "facemvs";
      f.model = "synth";
      buffer = AddExifFocal({buffer.begin(), buffer.end()}, f);
    }
  } else {
    cv::imencode(".png", bytes8, buffer);
    d.extension = ".png";
  }
  d.bytes.assign(buffer.begin(), buffer.end());
  return d;
}

Rigid3d SubjectMotion(const SynthOptions& o, const Camera& camera, const Eigen::Vector3d& center,
                      std::mt19937& rng) {
  Rigid3d motion;
  if (o.realism.motion_px <= 0) return motion;
  std::normal_distribution<double> gauss;
  std::uniform_real_distribution<double> unit(0, 1);
  // Metres per pixel at the head.
  const double metres = o.distance / camera.CalibrationMatrix()(0, 0);
  const double amount = o.realism.motion_px * metres * (0.3 + 0.7 * unit(rng));
  const Eigen::Vector3d shift = amount * Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng)).normalized();
  // A nod or turn of comparable size at the face, 0.1 m from the centre of rotation.
  const Eigen::Vector3d axis = Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng)).normalized();
  const double angle = 0.5 * amount / 0.1;
  motion.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(angle, axis));
  // Rotate about the head centre, then shift: subject -> world.
  motion.translation = center - motion.rotation * center + shift;
  return motion;
}

}  // namespace facemvs::synth_internal
