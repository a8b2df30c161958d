// Analytic stereo scenes shared by the mvs tests: a textured slanted plane or sphere cap
// rendered with Embree from cameras on an arc, with true depth maps.
#pragma once

#include <cmath>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "facemvs/core/sparse_model.h"
#include "facemvs/render/renderer.h"

namespace facemvs::test {

// A band-limited random texture, the kind of detail skin has at a few pixels.
inline cv::Mat Texture(int size, int seed) {
  cv::Mat t(size, size, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(t, cv::RNG::UNIFORM, 0, 255);
  cv::GaussianBlur(t, t, cv::Size(0, 0), 1.2);
  cv::normalize(t, t, 0, 255, cv::NORM_MINMAX);
  return t;
}

// Latitude-longitude sphere (or, with flat = true, a plane facing -z) with UVs.
inline TriangleMesh MakeSurface(bool flat) {
  TriangleMesh m;
  const int n = 200;
  for (int i = 0; i <= n; ++i) {
    for (int j = 0; j <= n; ++j) {
      const double u = static_cast<double>(j) / n, v = static_cast<double>(i) / n;
      Eigen::Vector3d p;
      if (flat) {
        p = Eigen::Vector3d(-0.3 + 0.6 * u, -0.3 + 0.6 * v, 0.6 + 0.1 * u);  // a slanted plane
      } else {
        const double theta = M_PI * (0.1 + 0.8 * v), phi = M_PI * (0.2 + 0.6 * u);
        p = Eigen::Vector3d(0.12 * std::sin(theta) * std::cos(phi), 0.12 * std::cos(theta),
                            0.6 - 0.12 * std::sin(theta) * std::sin(phi));
      }
      m.vertices.push_back(p.cast<float>());
      m.texcoords.emplace_back(static_cast<float>(u), static_cast<float>(v));
    }
  }
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      const int a = i * (n + 1) + j;
      m.faces.emplace_back(a, a + 1, a + n + 1);
      m.faces.emplace_back(a + 1, a + n + 2, a + n + 1);
    }
  }
  m.face_texcoords = m.faces;
  m.texture = Texture(1024, flat ? 1 : 2);
  return m;
}

struct Scene {
  SparseModel model;
  std::map<int, cv::Mat> images;
  std::map<int, cv::Mat> depths;
};

// Views on a horizontal arc around the point (0, 0, 0.6), the first one the reference.
inline Scene Render(const TriangleMesh& mesh, const std::vector<double>& angles_deg) {
  Scene s;
  Intrinsics k{700, 700, 320, 240};
  Camera camera = Camera::Create(CameraModel::kPinhole, 640, 480, k);
  s.model.cameras[1] = camera;
  auto renderer = CreateRenderer(RendererType::kEmbree, mesh);
  int id = 1;
  for (double angle : angles_deg) {
    const double a = angle * M_PI / 180;
    Image image;
    image.image_id = id;
    image.camera_id = 1;
    image.name = "v" + std::to_string(id) + ".png";
    const Eigen::Vector3d target(0, 0, 0.6);
    image.cam_from_world =
        LookAt(target + 0.6 * Eigen::Vector3d(std::sin(a), 0.05 * id - 0.15, -std::cos(a)),
               target, Eigen::Vector3d(0, -1, 0));
    const RenderResult r = renderer->Render(camera, image.cam_from_world);
    cv::Mat color8;
    r.color.convertTo(color8, CV_8U, 255);
    s.images[id] = color8;
    s.depths[id] = r.depth;
    s.model.images[id] = image;
    ++id;
  }
  return s;
}

}  // namespace facemvs::test
