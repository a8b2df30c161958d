#include "facemvs/synth/procedural_head.h"

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"
#include "noise.h"

namespace facemvs {
namespace {

using synth_internal::Fbm;

constexpr float kRadiusX = 0.078f, kRadiusY = 0.105f, kRadiusZ = 0.095f;

float Gauss2(float x, float y, float cx, float cy, float sx, float sy) {
  const float dx = (x - cx) / sx, dy = (y - cy) / sy;
  return std::exp(-0.5f * (dx * dx + dy * dy));
}

Eigen::Vector3f Direction(float theta, float phi) {
  return {std::sin(theta) * std::sin(phi), std::cos(theta), std::sin(theta) * std::cos(phi)};
}

// Radial displacement (metres) of facial features at direction d on the front.
float FeatureOffset(const Eigen::Vector3f& d) {
  if (d.z() <= 0) return 0;
  // Face-plane coordinates of the undeformed ellipsoid point.
  const float x = d.x() * kRadiusX, y = d.y() * kRadiusY;
  const float front = std::min(1.0f, d.z() * 1.6f);
  float offset = 0;
  // Nose: a ridge from between the eyes down to the tip, and the nostril wings.
  const float ridge_t = std::clamp((0.03f - y) / 0.055f, 0.0f, 1.0f);
  offset += 0.010f * ridge_t * Gauss2(x, y, 0, 0.03f - 0.055f * ridge_t, 0.0085f, 0.05f) *
            (y < 0.032f && y > -0.03f ? 1.0f : 0.0f);
  offset += 0.014f * Gauss2(x, y, 0, -0.02f, 0.010f, 0.009f);
  offset += 0.006f * (Gauss2(x, y, 0.014f, -0.024f, 0.006f, 0.006f) +
                      Gauss2(x, y, -0.014f, -0.024f, 0.006f, 0.006f));
  // Brow ridge and eye sockets.
  offset += 0.006f * Gauss2(x, y, 0, 0.045f, 0.05f, 0.008f);
  offset -= 0.012f * (Gauss2(x, y, 0.032f, 0.025f, 0.014f, 0.01f) +
                      Gauss2(x, y, -0.032f, 0.025f, 0.014f, 0.01f));
  // Eyeballs inside the sockets.
  offset += 0.005f * (Gauss2(x, y, 0.032f, 0.025f, 0.007f, 0.005f) +
                      Gauss2(x, y, -0.032f, 0.025f, 0.007f, 0.005f));
  // Cheekbones, lips and chin.
  offset += 0.004f * (Gauss2(x, y, 0.045f, -0.005f, 0.015f, 0.012f) +
                      Gauss2(x, y, -0.045f, -0.005f, 0.015f, 0.012f));
  offset += 0.007f * Gauss2(x, y, 0, -0.047f, 0.02f, 0.005f);
  offset += 0.006f * Gauss2(x, y, 0, -0.06f, 0.018f, 0.005f);
  offset -= 0.003f * Gauss2(x, y, 0, -0.053f, 0.02f, 0.0015f);
  offset += 0.008f * Gauss2(x, y, 0, -0.085f, 0.02f, 0.01f);
  return offset * front;
}

Eigen::Vector3f SurfacePoint(float theta, float phi) {
  const Eigen::Vector3f d = Direction(theta, phi);
  const Eigen::Vector3f e(d.x() * kRadiusX, d.y() * kRadiusY, d.z() * kRadiusZ);
  return e + FeatureOffset(d) * e.normalized();
}

// Skin albedo (RGB) at direction d, with brows, lips, eyes and hair placed on the face plane.
Eigen::Vector3f Albedo(const Eigen::Vector3f& d, uint32_t seed) {
  const Eigen::Vector3f p(d.x() * kRadiusX, d.y() * kRadiusY, d.z() * kRadiusZ);
  const float coarse = Fbm(p, 30.0f, 3, seed);        // blotches of about 3 cm
  const float fine = Fbm(p, 400.0f, 4, seed + 17u);    // pores and freckles down to ~0.3 mm
  const float mid = Fbm(p, 120.0f, 3, seed + 29u);
  Eigen::Vector3f skin(0.86f, 0.66f, 0.56f);
  skin *= 0.85f + 0.2f * coarse;
  skin *= 0.75f + 0.4f * fine * (0.6f + 0.8f * mid);
  const float x = p.x(), y = p.y();
  if (d.z() > 0) {
    const float brow = std::max(Gauss2(x, y, 0.032f, 0.043f, 0.016f, 0.004f),
                                Gauss2(x, y, -0.032f, 0.043f, 0.016f, 0.004f));
    skin = skin * (1 - 0.75f * brow * (0.6f + 0.4f * fine)) +
           brow * 0.15f * Eigen::Vector3f(0.25f, 0.15f, 0.1f);
    const float lips = std::max(Gauss2(x, y, 0, -0.047f, 0.018f, 0.0045f),
                                Gauss2(x, y, 0, -0.059f, 0.016f, 0.004f));
    skin = skin.cwiseProduct(Eigen::Vector3f(1.0f, 1.0f - 0.45f * lips, 1.0f - 0.35f * lips));
    const float eye = std::max(Gauss2(x, y, 0.032f, 0.025f, 0.009f, 0.0045f),
                               Gauss2(x, y, -0.032f, 0.025f, 0.009f, 0.0045f));
    const float iris = std::max(Gauss2(x, y, 0.032f, 0.025f, 0.0035f, 0.0035f),
                                Gauss2(x, y, -0.032f, 0.025f, 0.0035f, 0.0035f));
    skin = skin * (1 - eye) + eye * Eigen::Vector3f(0.9f, 0.88f, 0.85f);
    skin = skin * (1 - iris) + iris * Eigen::Vector3f(0.2f, 0.25f, 0.3f);
  }
  // Hair on top and at the back of the head.
  const float hair_line = d.y() - 0.55f + 0.35f * std::max(0.0f, -d.z());
  if (hair_line > 0) {
    const float h = std::min(1.0f, hair_line * 8);
    const float strands = Fbm(Eigen::Vector3f(p.x() * 6, p.y(), p.z() * 6), 300.0f, 3, seed + 3u);
    const Eigen::Vector3f hair = Eigen::Vector3f(0.25f, 0.17f, 0.1f) * (0.5f + strands);
    skin = skin * (1 - h) + h * hair;
  }
  return skin.cwiseMax(0.0f).cwiseMin(1.0f);
}

}  // namespace

void ProceduralHeadOptions::Check() const {
  if (rows < 8 || columns < 16) ThrowError("The procedural head needs at least 8 x 16 steps.");
  if (texture_size < 64 || texture_size > 8192) {
    ThrowError("The procedural head's texture size must be 64 to 8192.");
  }
}

TriangleMesh MakeProceduralHead(const ProceduralHeadOptions& options) {
  options.Check();
  TriangleMesh mesh;
  const int r = options.rows, c = options.columns;
  // A latitude-longitude grid with a duplicated seam column for the UV map; phi = 0 is +Z.
  for (int i = 0; i <= r; ++i) {
    const float theta = static_cast<float>(M_PI) * i / r;
    for (int j = 0; j <= c; ++j) {
      const float phi = 2.0f * static_cast<float>(M_PI) * j / c - static_cast<float>(M_PI);
      mesh.vertices.push_back(SurfacePoint(theta, phi));
      mesh.texcoords.emplace_back(static_cast<float>(j) / c, 1.0f - static_cast<float>(i) / r);
    }
  }
  const auto id = [&](int i, int j) { return i * (c + 1) + j; };
  for (int i = 0; i < r; ++i) {
    for (int j = 0; j < c; ++j) {
      if (i > 0) mesh.faces.emplace_back(id(i, j), id(i + 1, j), id(i, j + 1));
      if (i < r - 1) mesh.faces.emplace_back(id(i, j + 1), id(i + 1, j), id(i + 1, j + 1));
    }
  }
  mesh.face_texcoords = mesh.faces;  // one texture coordinate per grid vertex
  mesh.ComputeVertexNormals();
  // The seam's two copies of each vertex must share one normal.
  for (int i = 0; i <= r; ++i) {
    const Eigen::Vector3f n = (mesh.normals[id(i, 0)] + mesh.normals[id(i, c)]).normalized();
    mesh.normals[id(i, 0)] = mesh.normals[id(i, c)] = n;
  }

  const int t = options.texture_size;
  mesh.texture = cv::Mat(t, t, CV_8UC3);
  cv::parallel_for_(cv::Range(0, t), [&](const cv::Range& range) {
    for (int y = range.start; y < range.end; ++y) {
      const float theta = static_cast<float>(M_PI) * (y + 0.5f) / t;
      for (int x = 0; x < t; ++x) {
        const float phi = 2.0f * static_cast<float>(M_PI) * (x + 0.5f) / t - static_cast<float>(M_PI);
        const Eigen::Vector3f rgb = Albedo(Direction(theta, phi), options.seed);
        mesh.texture.at<cv::Vec3b>(y, x) = cv::Vec3b(cv::saturate_cast<uchar>(rgb.z() * 255),
                                                     cv::saturate_cast<uchar>(rgb.y() * 255),
                                                     cv::saturate_cast<uchar>(rgb.x() * 255));
      }
    }
  });
  mesh.texture_name = "procedural_head.png";
  return mesh;
}

}  // namespace facemvs
