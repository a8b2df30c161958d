#include "facemvs/mvs/plane_sweep.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"
#include "facemvs/render/renderer.h"

namespace facemvs {
namespace {

// A band-limited random texture, the kind of detail skin has at a few pixels.
cv::Mat Texture(int size, int seed) {
  cv::Mat t(size, size, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(t, cv::RNG::UNIFORM, 0, 255);
  cv::GaussianBlur(t, t, cv::Size(0, 0), 1.2);
  cv::normalize(t, t, 0, 255, cv::NORM_MINMAX);
  return t;
}

// Latitude-longitude sphere (or, with flat = true, a plane facing -z) with UVs.
TriangleMesh MakeSurface(bool flat) {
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

Scene Render(const TriangleMesh& mesh) {
  Scene s;
  Intrinsics k{700, 700, 320, 240};
  Camera camera = Camera::Create(CameraModel::kPinhole, 640, 480, k);
  s.model.cameras[1] = camera;
  auto renderer = CreateRenderer(RendererType::kEmbree, mesh);
  int id = 1;
  for (double angle : {0.0, -16.0, -8.0, 8.0, 16.0}) {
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

class PlaneSweepScene : public ::testing::TestWithParam<bool> {};

// Issue 5, analytic scenes: median depth error <= 0.05 % of the depth.
TEST_P(PlaneSweepScene, MedianDepthErrorBelowFiveHundredthsOfAPercent) {
  const Scene s = Render(MakeSurface(GetParam()));
  PlaneSweepOptions o;
  o.num_planes = 128;
  const std::vector<int> sources = SelectSourceViews(s.model, 1, o);
  ASSERT_EQ(sources.size(), 4u);
  const DepthMapResult r = ComputeDepthMap(s.model, s.images, 1, sources, {0.4, 0.9}, o);
  std::vector<double> errors;
  int truth_pixels = 0;
  for (int y = 0; y < 480; ++y) {
    for (int x = 0; x < 640; ++x) {
      const float t = s.depths.at(1).at<float>(y, x);
      if (t <= 0) continue;
      ++truth_pixels;
      const float d = r.depth.at<float>(y, x);
      if (d > 0) errors.push_back(std::abs(d - t) / t);
    }
  }
  ASSERT_GT(errors.size(), 1000u);
  std::sort(errors.begin(), errors.end());
  const double median = errors[errors.size() / 2];
  std::printf("%s: %zu of %d pixels with depth, median relative error %.2e, 90%% %.2e\n",
              GetParam() ? "plane" : "sphere", errors.size(), truth_pixels, median,
              errors[errors.size() * 9 / 10]);
  EXPECT_LE(median, 5e-4);
  EXPECT_GT(errors.size(), 0.6 * truth_pixels);
}

INSTANTIATE_TEST_SUITE_P(PlaneAndSphere, PlaneSweepScene, ::testing::Bool(),
                         [](const auto& info) { return info.param ? "plane" : "sphere"; });

}  // namespace
}  // namespace facemvs
