#include "facemvs/render/renderer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/file_util.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/render/ray_caster.h"

namespace facemvs {
namespace {

// Icosphere: subdividing keeps the chord error (sagitta) far below the 1e-4 depth tolerance.
TriangleMesh MakeSphere(const Eigen::Vector3f& center, float radius, int subdivisions) {
  const float t = (1.0f + std::sqrt(5.0f)) / 2.0f;
  std::vector<Eigen::Vector3f> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0},
                                    {0, -1, t}, {0, 1, t}, {0, -1, -t}, {0, 1, -t},
                                    {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  std::vector<Eigen::Vector3i> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                    {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                    {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                    {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (auto& p : v) p.normalize();
  for (int s = 0; s < subdivisions; ++s) {
    std::map<std::pair<int, int>, int> mid;
    const auto midpoint = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[a] + v[b]).normalized());
      return mid[key] = static_cast<int>(v.size()) - 1;
    };
    std::vector<Eigen::Vector3i> next;
    for (const auto& tri : f) {
      const int a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]),
                c = midpoint(tri[2], tri[0]);
      next.insert(next.end(), {{tri[0], a, c}, {tri[1], b, a}, {tri[2], c, b}, {a, b, c}});
    }
    f = next;
  }
  TriangleMesh mesh;
  for (const auto& p : v) mesh.vertices.push_back(center + radius * p);
  mesh.faces = f;
  mesh.ComputeVertexNormals();
  return mesh;
}

Camera TestCamera(bool distorted) {
  Intrinsics k;
  k.fx = k.fy = 900;
  k.cx = 320, k.cy = 240;
  if (distorted) k.k1 = -0.1, k.k2 = 0.02;
  return Camera::Create(distorted ? CameraModel::kOpenCV : CameraModel::kPinhole, 640, 480, k);
}

// Relative depth error against an analytic ray cast, over pixels where the surface is not
// seen at a grazing angle (the tessellation is exact up to its chord error there).
template <typename AnalyticHit>
double MaxRelativeDepthError(const RenderResult& r, const Camera& camera, AnalyticHit hit) {
  double worst = 0;
  int counted = 0;
  for (int y = 0; y < camera.height; ++y) {
    for (int x = 0; x < camera.width; ++x) {
      const Eigen::Vector2d n = camera.CamFromImg({x + 0.5, y + 0.5});
      double z = 0, cos_angle = 0;
      if (!hit(Eigen::Vector3d(n.x(), n.y(), 1.0), &z, &cos_angle) || cos_angle < 0.5) continue;
      if (r.mask.at<uint8_t>(y, x) == 0) return 1.0;  // a hole where the surface is
      worst = std::max(worst, std::abs(r.depth.at<float>(y, x) - z) / z);
      ++counted;
    }
  }
  EXPECT_GT(counted, 1000);
  return worst;
}

class RendererDepth : public ::testing::TestWithParam<std::tuple<RendererType, bool>> {};

TEST_P(RendererDepth, SphereAndPlaneMatchAnalyticRayCast) {
  const auto [type, distorted] = GetParam();
  const Camera camera = TestCamera(distorted);
  // Camera at the origin looking down +z; sphere of radius 0.1 at 0.6 m.
  const Eigen::Vector3d c(0.02, -0.01, 0.6);
  const double radius = 0.1;
  const TriangleMesh sphere = MakeSphere(c.cast<float>(), static_cast<float>(radius), 6);
  auto renderer = CreateRenderer(type, sphere);
  const RenderResult r = renderer->Render(camera, Rigid3d());
  const double sphere_error = MaxRelativeDepthError(
      r, camera, [&](const Eigen::Vector3d& d, double* z, double* cos_angle) {
        const double a = d.squaredNorm(), b = -2 * d.dot(c), cc = c.squaredNorm() - radius * radius;
        const double disc = b * b - 4 * a * cc;
        if (disc < 0) return false;
        const double t = (-b - std::sqrt(disc)) / (2 * a);
        *z = t;  // d.z() == 1
        const Eigen::Vector3d p = t * d;
        *cos_angle = -(p - c).normalized().dot(d.normalized());
        return true;
      });
  EXPECT_LE(sphere_error, 1e-4);

  // A tilted plane through (0, 0, 0.8) with normal (0.3, 0.2, -1).
  const Eigen::Vector3d p0(0, 0, 0.8), normal = Eigen::Vector3d(0.3, 0.2, -1).normalized();
  const Eigen::Vector3d e1 = normal.unitOrthogonal(), e2 = normal.cross(e1);
  TriangleMesh plane;
  for (int i = 0; i < 4; ++i) {
    const double s = (i & 1) ? 1 : -1, t = (i & 2) ? 1 : -1;
    plane.vertices.push_back((p0 + 2 * s * e1 + 2 * t * e2).cast<float>());
  }
  plane.faces = {{0, 1, 3}, {0, 3, 2}};
  auto plane_renderer = CreateRenderer(type, plane);
  const RenderResult rp = plane_renderer->Render(camera, Rigid3d());
  const double plane_error = MaxRelativeDepthError(
      rp, camera, [&](const Eigen::Vector3d& d, double* z, double* cos_angle) {
        *z = normal.dot(p0) / normal.dot(d);
        *cos_angle = std::abs(normal.dot(d.normalized()));
        return true;
      });
  EXPECT_LE(plane_error, 1e-4);
}

INSTANTIATE_TEST_SUITE_P(
    BothBackends, RendererDepth,
    ::testing::Combine(::testing::Values(RendererType::kEmbree, RendererType::kOSMesa),
                       ::testing::Bool()));

double MaskIoU(const cv::Mat& a, const cv::Mat& b) {
  const double inter = cv::countNonZero(a & b), uni = cv::countNonZero(a | b);
  return uni > 0 ? inter / uni : 1.0;
}

double Psnr(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat diff;
  cv::absdiff(a, b, diff);
  diff = diff.mul(diff);
  const cv::Scalar s = cv::mean(diff);
  return -10 * std::log10((s[0] + s[1] + s[2]) / 3);
}

// Both back-ends draw the same scene: they agree up to silhouette pixels and filtering.
void ExpectBackendsAgree(const TriangleMesh& mesh, const Eigen::Vector3d& center,
                         bool distorted) {
  Intrinsics k;
  k.fx = k.fy = 400 / std::tan(20 * M_PI / 180);
  k.cx = 400, k.cy = 300;
  if (distorted) k.k1 = -0.08, k.k2 = 0.01;
  const Camera camera =
      Camera::Create(distorted ? CameraModel::kOpenCV : CameraModel::kPinhole, 800, 600, k);
  auto embree = CreateRenderer(RendererType::kEmbree, mesh);
  auto osmesa = CreateRenderer(RendererType::kOSMesa, mesh);
  for (double angle : {-60.0, 0.0, 35.0}) {
    const double a = angle * M_PI / 180;
    const Eigen::Vector3d eye = center + 0.6 * Eigen::Vector3d(std::sin(a), 0.05, std::cos(a));
    const Rigid3d cam_from_world = LookAt(eye, center, Eigen::Vector3d::UnitY());
    const RenderResult re = embree->Render(camera, cam_from_world);
    const RenderResult ro = osmesa->Render(camera, cam_from_world);
    const double iou = MaskIoU(re.mask, ro.mask);
    const double psnr = Psnr(re.color, ro.color);
    std::printf("angle %.0f distorted %d: PSNR %.2f dB, mask IoU %.5f\n", angle, distorted, psnr,
                iou);
    EXPECT_GE(psnr, 35.0);
    EXPECT_GE(iou, 0.995);
  }
}

TEST(RendererAgreement, SharedScanEmbreeVsOSMesa) {
  const std::string path = std::string(FACEMVS_SHARED_DIR) + "/scans/lee_perry_smith/head.obj";
  if (!FileExists(path)) GTEST_SKIP() << "shared scan not found at " << path;
  const TriangleMesh mesh = ReadObjFile(path);
  ASSERT_TRUE(mesh.HasTexture());
  const Eigen::AlignedBox3f box = mesh.BoundingBox();
  const Eigen::Vector3d center(box.center().x(), box.max().y() - 0.11, box.center().z());
  ExpectBackendsAgree(mesh, center, false);
  ExpectBackendsAgree(mesh, center, true);
}

TEST(RayCaster, OcclusionOnSphere) {
  const TriangleMesh sphere = MakeSphere({0, 0, 0}, 1, 3);
  RayCaster caster(sphere);
  const RayHit hit = caster.Intersect({0, 0, -3}, {0, 0, 1});
  ASSERT_TRUE(hit.hit);
  EXPECT_NEAR(hit.t, 2.0, 2e-2);
  EXPECT_TRUE(caster.Occluded({0, 0, -3}, {0, 0, 1}, 0, 10));
  EXPECT_FALSE(caster.Occluded({0, 0, -3}, {0, 1, 0}, 0, 10));
}

}  // namespace
}  // namespace facemvs
