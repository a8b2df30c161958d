#include "facemvs/mvs/fusion.h"

#include <Eigen/Dense>
#include <chrono>
#include <cmath>
#include <opencv2/core/utility.hpp>
#include <vector>

#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/mesh_io.h"
#include "facemvs/core/progress.h"
#include "facemvs/core/sparse_model.h"
#include "facemvs/core/subject.h"

namespace facemvs {
namespace {

struct View {
  const Image* image;
  uint32_t index;  // in the dense model's images file, as COLMAP's .vis files count
  Eigen::Matrix3d k, k_inv, r;  // r: cam_from_world rotation
  Eigen::Vector3d t, center;
  Eigen::Matrix3d kr;  // k r and k t: a world point straight to homogeneous pixels
  Eigen::Vector3d kt;
  cv::Mat depth, normals, color;
  cv::Mat used;  // CV_8U: pixel already merged into a point
};

}  // namespace

void FusionOptions::Check() const {
  if (workspace.empty()) ThrowError("fuse needs --workspace.");
  if (depth_type != "geometric" && depth_type != "photometric") {
    ThrowError("--depth-type must be geometric or photometric.");
  }
  if (min_views < 1 || min_points < 1 || !(max_reprojection_px > 0) || !(max_relative_depth > 0) ||
      !(max_normal_deg > 0)) {
    ThrowError("Fusion tolerances must be positive.");
  }
  if (!(min_view_share >= 0 && min_view_share <= 1)) {
    ThrowError("--min-view-share must be in [0, 1].");
  }
  if (!(facing_deg > 0 && facing_deg < 90)) {
    ThrowError("--facing-angle must be in (0, 90) degrees.");
  }
  if (!(min_frustum_fraction >= 0 && min_frustum_fraction <= 1)) {
    ThrowError("--min-frustum-fraction must be in [0, 1].");
  }
}

FusionSummary RunFusion(const FusionOptions& o, TriangleMesh* cloud_out) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  const std::string dense = JoinPath(o.workspace, "dense");
  if (!FileExists(JoinPath(dense, "sparse/cameras.txt"))) {
    ThrowError("fuse: '", dense, "' has no undistorted cameras; run 'facemvs depth' first.");
  }
  const SparseModel model = ReadSparseModelText(JoinPath(dense, "sparse"));
  std::vector<View> views;
  uint32_t index_in_model = 0;  // counts every image, with or without a depth map
  for (const auto& [id, image] : model.images) {
    const uint32_t index = index_in_model++;
    const std::string depth_path =
        JoinPath(dense, "stereo/depth_maps/" + image.name + "." + o.depth_type + ".bin");
    if (!FileExists(depth_path)) continue;
    View v;
    v.image = &image;
    v.index = index;
    v.k = model.CameraOf(image).CalibrationMatrix();
    v.k_inv = v.k.inverse();
    v.r = image.cam_from_world.rotation.toRotationMatrix();
    v.t = image.cam_from_world.translation;
    v.center = -(v.r.transpose() * v.t);
    v.kr = v.k * v.r;
    v.kt = v.k * v.t;
    v.depth = ReadDenseMapFile(depth_path);
    const std::string normal_path =
        JoinPath(dense, "stereo/normal_maps/" + image.name + "." + o.depth_type + ".bin");
    v.normals = FileExists(normal_path) ? ReadDenseMapFile(normal_path) : cv::Mat();
    v.color = ReadImage(JoinPath(dense, "images/" + image.name));
    if (v.color.size() != v.depth.size()) {
      ThrowError("fuse: depth map '", depth_path, "' does not match the size of its image.");
    }
    v.used = cv::Mat::zeros(v.depth.size(), CV_8U);
    views.push_back(std::move(v));
  }
  if (views.empty()) {
    ThrowError("fuse: no ", o.depth_type, " depth maps in '", JoinPath(dense, "stereo/depth_maps"),
               "'; run 'facemvs depth' first.");
  }
  const double cos_normal = std::cos(o.max_normal_deg * M_PI / 180);
  const double cos_facing = std::cos(o.facing_deg * M_PI / 180);
  // Every camera of the model, with or without a depth map, counts for the subject test.
  const Frusta frusta(model);
  const auto in_subject = [&](const Eigen::Vector3d& p) {
    return o.min_frustum_fraction <= 0 || frusta.Fraction(p) >= o.min_frustum_fraction;
  };
  int64_t outside_subject = 0;
  TriangleMesh cloud;
  PointVisibility visibility;
  // A pixel of another view that matches a reference pixel's point (before the test of
  // whether that pixel is merged already).
  struct Candidate {
    uint32_t view;
    int x, y;
  };
  // A reference pixel's point and the other views' pixels that match it.
  struct Seed {
    int x;
    int facing;  // views that face the point, itself included, for min_view_share
    Eigen::Vector3d p, n;
    size_t begin, end;  // in the row's candidates
  };
  struct Row {
    std::vector<Seed> seeds;
    std::vector<Candidate> candidates;
  };
  const auto point_of = [](const View& v, int x, int y) {
    const Eigen::Vector3d q =
        v.depth.at<float>(y, x) * (v.k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1));
    return Eigen::Vector3d(v.r.transpose() * (q - v.t));
  };
  const auto normal_of = [](const View& v, int x, int y) {
    if (v.normals.empty()) return Eigen::Vector3d(Eigen::Vector3d::Zero());
    const cv::Vec3f nc = v.normals.at<cv::Vec3f>(y, x);
    return Eigen::Vector3d(v.r.transpose() * Eigen::Vector3d(nc[0], nc[1], nc[2]));
  };
  Progress progress("fuse", views.size());
  for (size_t vi = 0; vi < views.size(); ++vi) {
    View& ref = views[vi];
    // Each pixel's matches in the other views, in parallel: `used` only grows, and it is
    // read here as it stood before this view, so the pass below, in pixel order, gives the
    // points a single pass would.
    std::vector<Row> rows(ref.depth.rows);
    cv::parallel_for_(cv::Range(0, ref.depth.rows), [&](const cv::Range& range) {
      for (int y = range.start; y < range.end; ++y) {
        Row& row = rows[y];
        for (int x = 0; x < ref.depth.cols; ++x) {
          const float d = ref.depth.at<float>(y, x);
          if (d <= 0 || ref.used.at<uint8_t>(y, x)) continue;
          Seed seed;
          seed.x = x;
          seed.facing = 1;
          seed.p = point_of(ref, x, y);
          seed.n = normal_of(ref, x, y);
          seed.begin = row.candidates.size();
          const Eigen::Vector3d& p = seed.p;
          const Eigen::Vector3d& n = seed.n;
          const Eigen::Vector3d n_unit = n.norm() > 0 ? n.normalized() : Eigen::Vector3d::Zero();
          for (size_t vj = 0; vj < views.size(); ++vj) {
            if (vj == vi) continue;
            const View& other = views[vj];
            // The pinhole's last row is (0, 0, 1): the homogeneous pixel's z is the depth.
            const Eigen::Vector3d q = other.kr * p + other.kt;
            if (q.z() <= 0) continue;
            const int ox = static_cast<int>(std::floor(q.x() / q.z()));
            const int oy = static_cast<int>(std::floor(q.y() / q.z()));
            if (ox < 0 || oy < 0 || ox >= other.depth.cols || oy >= other.depth.rows) continue;
            const float od = other.depth.at<float>(oy, ox);
            // A view whose depth there lies in front of the point sees something else.
            const bool occluded = od > 0 && od < (1 - o.max_relative_depth) * q.z();
            const Eigen::Vector3d to_camera = other.center - p;
            if (!occluded && n_unit.dot(to_camera) >= cos_facing * to_camera.norm()) {
              ++seed.facing;
            }
            if (other.used.at<uint8_t>(oy, ox)) continue;
            if (od <= 0 || std::abs(od - q.z()) > o.max_relative_depth * q.z()) continue;
            const Eigen::Vector3d op = point_of(other, ox, oy);
            const Eigen::Vector3d back = ref.k * (ref.r * op + ref.t);
            if ((back.head<2>() / back.z() - Eigen::Vector2d(x + 0.5, y + 0.5)).norm() >
                o.max_reprojection_px) {
              continue;
            }
            const Eigen::Vector3d on = normal_of(other, ox, oy);
            if (n.norm() > 0 && on.norm() > 0 && n.dot(on) < cos_normal) continue;
            row.candidates.push_back({static_cast<uint32_t>(vj), ox, oy});
          }
          seed.end = row.candidates.size();
          row.seeds.push_back(seed);
        }
      }
    });
    for (int y = 0; y < ref.depth.rows; ++y) {
      const Row& row = rows[y];
      for (const Seed& seed : row.seeds) {
        const int x = seed.x;
        Eigen::Vector3d sum_p = seed.p, sum_n = seed.n, sum_c = Eigen::Vector3d::Zero();
        const cv::Vec3b c0 = ref.color.at<cv::Vec3b>(y, x);
        sum_c += Eigen::Vector3d(c0[2], c0[1], c0[0]);
        int count = 1;
        std::vector<std::pair<size_t, cv::Point>> members = {{vi, cv::Point(x, y)}};
        for (size_t i = seed.begin; i < seed.end; ++i) {
          const Candidate& m = row.candidates[i];
          View& other = views[m.view];
          if (other.used.at<uint8_t>(m.y, m.x)) continue;  // merged by an earlier pixel here
          sum_p += point_of(other, m.x, m.y);
          sum_n += normal_of(other, m.x, m.y);
          const cv::Vec3b c = other.color.at<cv::Vec3b>(m.y, m.x);
          sum_c += Eigen::Vector3d(c[2], c[1], c[0]);
          ++count;
          members.emplace_back(m.view, cv::Point(m.x, m.y));
        }
        if (count < o.min_views || count < std::ceil(o.min_view_share * seed.facing - 1e-9)) {
          continue;
        }
        std::vector<uint32_t> seen;
        for (const auto& [v, pt] : members) {
          views[v].used.at<uint8_t>(pt) = 1;
          seen.push_back(views[v].index);
        }
        if (!in_subject(sum_p / count)) {
          ++outside_subject;
          continue;
        }
        visibility.push_back(std::move(seen));
        cloud.vertices.push_back((sum_p / count).cast<float>());
        const Eigen::Vector3d mean_n = sum_n.norm() > 0 ? sum_n.normalized() : Eigen::Vector3d(0, 0, 1);
        cloud.normals.push_back(mean_n.cast<float>());
        cloud.colors.push_back((sum_c / (255.0 * count)).cast<float>());
      }
    }
    progress.Tick();
  }
  progress.Finish();
  // A few dozen chance agreements (noise, a wrong camera) are not a surface either.
  if (static_cast<int64_t>(cloud.vertices.size()) < o.min_points) {
    ThrowError("fuse: only ", cloud.vertices.size(), " points are seen consistently in ",
               o.min_views,
               " views, so the photos show no common surface from these cameras; check that the "
               "photos and cameras belong together (WS/dense/stereo/depth_maps), or lower "
               "--min-views or --min-view-share.");
  }
  // The visibility list first: a fused.ply on disk always has its .vis beside it.
  WriteVisibilityFile(visibility, JoinPath(o.workspace, "fused.ply.vis"));
  WritePlyFile(cloud, JoinPath(o.workspace, "fused.ply"));
  FusionSummary s;
  s.views = static_cast<int>(views.size());
  s.points = static_cast<int64_t>(cloud.vertices.size());
  s.outside_subject = outside_subject;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (cloud_out) *cloud_out = std::move(cloud);
  return s;
}

}  // namespace facemvs
