#include "facemvs/mvs/fusion.h"

#include <Eigen/Dense>
#include <atomic>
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
#include "fusion_kernel.h"
#include "view_selection.h"

namespace facemvs {
namespace {

struct View {
  const Image* image;
  uint32_t index;  // in the dense model's images file, as COLMAP's .vis files count
  Eigen::Matrix3d k, k_inv, r;  // r: cam_from_world rotation
  Eigen::Vector3d t, center;
  internal::FusionView projection;  // K R, K t, the centre and the depth map, for the kernel
  // Per pixel: the depth (0: none; negated once the pixel is merged into a point, which keeps
  // the lookups to one array) and the normal in the camera's frame (0 without a normal map).
  cv::Mat_<float> depth;
  cv::Mat_<cv::Vec3f> normals;
  cv::Mat color;
  // Every pixel with a depth has a unit normal that faces this camera, as facemvs's own maps
  // do; fusion then skips, exactly, the views a point's surface turns away from.
  bool normals_face_camera = false;

  bool Used(int x, int y) const { return depth(y, x) < 0; }
  void MarkUsed(int x, int y) { depth(y, x) = -std::abs(depth(y, x)); }
};

bool NormalsFaceCamera(const View& v) {
  for (int y = 0; y < v.depth.rows; ++y) {
    for (int x = 0; x < v.depth.cols; ++x) {
      if (!(v.depth(y, x) > 0)) continue;
      const cv::Vec3f& nc = v.normals(y, x);
      const Eigen::Vector3d n(nc[0], nc[1], nc[2]);
      if (!(std::abs(n.norm() - 1) < 1e-3) ||
          !(n.dot(v.k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1)) < 0)) {
        return false;
      }
    }
  }
  return true;
}

std::string DepthMapPath(const FusionOptions& o, const std::string& dense,
                         const std::string& name) {
  return JoinPath(dense, "stereo/depth_maps/" + name + "." + o.depth_type + ".bin");
}

View LoadView(const FusionOptions& o, const std::string& dense, const SparseModel& model,
              const Image& image, uint32_t index) {
  View v;
  const std::string depth_path = DepthMapPath(o, dense, image.name);
  v.image = &image;
  v.index = index;
  v.k = model.CameraOf(image).CalibrationMatrix();
  v.k_inv = v.k.inverse();
  v.r = image.cam_from_world.rotation.toRotationMatrix();
  v.t = image.cam_from_world.translation;
  v.center = -(v.r.transpose() * v.t);
  const cv::Mat depth = ReadDenseMapFile(depth_path);
  const std::string normal_path =
      JoinPath(dense, "stereo/normal_maps/" + image.name + "." + o.depth_type + ".bin");
  const cv::Mat normals = FileExists(normal_path) ? ReadDenseMapFile(normal_path) : cv::Mat();
  v.color = ReadImage(JoinPath(dense, "images/" + image.name));
  if (depth.type() != CV_32F || v.color.size() != depth.size()) {
    ThrowError("fuse: depth map '", depth_path,
               "' is not one channel of the size of its image; re-run 'facemvs depth'.");
  }
  if (!normals.empty() && (normals.type() != CV_32FC3 || normals.size() != depth.size())) {
    ThrowError("fuse: normal map '", normal_path,
               "' is not three channels of the size of its depth map; re-run 'facemvs depth'.");
  }
  // A depth that is not a positive number is none.
  v.depth = cv::Mat_<float>(depth.size());
  for (int y = 0; y < depth.rows; ++y) {
    for (int x = 0; x < depth.cols; ++x) {
      const float d = depth.at<float>(y, x);
      v.depth(y, x) = d > 0 && std::isfinite(d) ? d : 0.0f;
    }
  }
  v.normals = normals.empty() ? cv::Mat_<cv::Vec3f>(depth.size(), cv::Vec3f(0, 0, 0))
                              : cv::Mat_<cv::Vec3f>(normals);
  v.normals_face_camera = NormalsFaceCamera(v);
  const Eigen::Matrix3d kr = v.k * v.r;
  const Eigen::Vector3d kt = v.k * v.t;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) v.projection.kr[3 * r + c] = kr(r, c);
    v.projection.kt[r] = kt[r];
    v.projection.center[r] = v.center[r];
  }
  v.projection.cols = v.depth.cols;
  v.projection.rows = v.depth.rows;
  v.projection.depth = v.depth[0];  // the buffer stays put when the View is moved
  v.projection.stride = v.depth.step1();
  return v;
}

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
  // The views with a depth map, then loaded in parallel (reading and decoding is a tenth of
  // fusion's time); the first failure in the model's order is the one reported.
  std::vector<std::pair<const Image*, uint32_t>> with_depth;
  uint32_t index_in_model = 0;  // counts every image, with or without a depth map
  for (const auto& [id, image] : model.images) {
    const uint32_t index = index_in_model++;
    if (FileExists(DepthMapPath(o, dense, image.name))) with_depth.emplace_back(&image, index);
  }
  std::vector<View> views(with_depth.size());
  mvs_internal::ParallelForInOrder(static_cast<int>(with_depth.size()), [&](int i) {
    views[i] = LoadView(o, dense, model, *with_depth[i].first, with_depth[i].second);
  });
  if (views.empty()) {
    ThrowError("fuse: no ", o.depth_type, " depth maps in '", JoinPath(dense, "stereo/depth_maps"),
               "'; run 'facemvs depth' first.");
  }
  const double cos_normal = std::cos(o.max_normal_deg * M_PI / 180);
  const double cos_facing = std::cos(o.facing_deg * M_PI / 180);
  // A view more than 90 + max_normal_deg degrees from a point's normal holds no pixel of that
  // surface whose normal (facing that view) is within max_normal_deg of it, and does not face
  // it; 2 degrees spare the gap between the point's ray and its pixel's.
  const double cull_deg = 90 + o.max_normal_deg + 2;
  const double cos_cull = cull_deg < 180 ? std::cos(cull_deg * M_PI / 180) : -2;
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
    size_t begin = 0, end = 0;  // in the row's candidates
  };
  struct Row {
    std::vector<Seed> seeds;
    std::vector<Candidate> candidates;
  };
  // A candidate as the view-by-view pass finds it, before it is grouped by seed.
  struct Hit {
    uint32_t seed;
    Candidate candidate;
  };
  // A probe of one seed in one other view, its pixel's line prefetched before it is read.
  using Probe = internal::FusionProbe;
  const auto point_of = [](const View& v, int x, int y) {
    const Eigen::Vector3d q =
        std::abs(v.depth(y, x)) * (v.k_inv * Eigen::Vector3d(x + 0.5, y + 0.5, 1));
    return Eigen::Vector3d(v.r.transpose() * (q - v.t));
  };
  const auto normal_of = [](const View& v, int x, int y) {
    const cv::Vec3f& nc = v.normals(y, x);
    return Eigen::Vector3d(v.r.transpose() * Eigen::Vector3d(nc[0], nc[1], nc[2]));
  };
  std::vector<std::pair<size_t, cv::Point>> members;  // of the seed being merged
  std::atomic<int64_t> total_lookups{0}, total_skipped{0};
  Progress progress("fuse", views.size());
  for (size_t vi = 0; vi < views.size(); ++vi) {
    View& ref = views[vi];
    // Each pixel's matches in the other views, in parallel: `used` only grows, and it is
    // read here as it stood before this view, so the pass below, in pixel order, gives the
    // points a single pass would.
    std::vector<Row> rows(ref.depth.rows);
    cv::parallel_for_(cv::Range(0, ref.depth.rows), [&](const cv::Range& range) {
      std::vector<Hit> hits;
      std::vector<Probe> probes;
      internal::FusionSeeds row_seeds;
      std::vector<size_t> offsets;
      int64_t lookups = 0, skipped = 0;
      for (int y = range.start; y < range.end; ++y) {
        Row& row = rows[y];
        row_seeds.Clear();
        for (int x = 0; x < ref.depth.cols; ++x) {
          if (!(ref.depth(y, x) > 0)) continue;  // no depth, or merged already
          Seed seed;
          seed.x = x;
          seed.facing = 1;
          seed.p = point_of(ref, x, y);
          seed.n = normal_of(ref, x, y);
          const Eigen::Vector3d n_unit =
              seed.n.norm() > 0 ? seed.n.normalized() : Eigen::Vector3d::Zero();
          row.seeds.push_back(seed);
          row_seeds.Add(seed.p.data(), n_unit.data());
        }
        // Once most pixels are merged a row's seeds are sparse, and looking each up in the
        // other views missed the cache every time (most of fusion's time). So view by view:
        // first every seed's pixel there, prefetched, then the tests, by which time the lines
        // have arrived.
        hits.clear();
        for (size_t vj = 0; vj < views.size(); ++vj) {
          if (vj == vi) continue;
          const View& other = views[vj];
          const bool cull =
              o.skip_turned_away && ref.normals_face_camera && other.normals_face_camera;
          probes.clear();
          internal::FusionTests tests;
          tests.cull = cull;
          tests.cos_cull = cos_cull;
          tests.cos_facing = cos_facing;
          skipped += internal::ProjectSeeds(row_seeds, other.projection, tests, &probes);
          lookups += static_cast<int64_t>(probes.size());
          // Then depth and reprojection; the pixels that pass have their normals prefetched.
          size_t passed = 0;
          for (const Probe& probe : probes) {
            Seed& seed = row.seeds[probe.seed];
            const float stored = other.depth(probe.y, probe.x);
            const float od = std::abs(stored);
            // A view whose depth there lies in front of the point sees something else.
            const bool occluded = od > 0 && od < (1 - o.max_relative_depth) * probe.z;
            if (!occluded && probe.faces) ++seed.facing;
            if (stored < 0) continue;  // merged already
            if (od <= 0 || std::abs(od - probe.z) > o.max_relative_depth * probe.z) continue;
            const Eigen::Vector3d op = point_of(other, probe.x, probe.y);
            const Eigen::Vector3d back = ref.k * (ref.r * op + ref.t);
            if ((back.head<2>() / back.z() - Eigen::Vector2d(seed.x + 0.5, y + 0.5)).norm() >
                o.max_reprojection_px) {
              continue;
            }
            __builtin_prefetch(&other.normals(probe.y, probe.x));
            probes[passed++] = probe;
          }
          for (size_t i = 0; i < passed; ++i) {
            const Probe& probe = probes[i];
            const Eigen::Vector3d& n = row.seeds[probe.seed].n;
            const Eigen::Vector3d on = normal_of(other, probe.x, probe.y);
            if (n.norm() > 0 && on.norm() > 0 && n.dot(on) < cos_normal) continue;
            hits.push_back({probe.seed, {static_cast<uint32_t>(vj), probe.x, probe.y}});
          }
        }
        // Grouped by seed, each seed's candidates still in view order (a stable counting
        // sort), so the merge below sums them in the order it always has.
        offsets.assign(row.seeds.size() + 1, 0);
        for (const Hit& h : hits) ++offsets[h.seed + 1];
        for (size_t si = 0; si < row.seeds.size(); ++si) {
          offsets[si + 1] += offsets[si];
          row.seeds[si].begin = offsets[si];
          row.seeds[si].end = offsets[si + 1];
        }
        row.candidates.resize(hits.size());
        for (const Hit& h : hits) row.candidates[offsets[h.seed]++] = h.candidate;
      }
      total_lookups += lookups;
      total_skipped += skipped;
    });
    for (int y = 0; y < ref.depth.rows; ++y) {
      const Row& row = rows[y];
      for (const Seed& seed : row.seeds) {
        const int x = seed.x;
        // Most seeds are left over from earlier views and fail the counts: count first, then
        // sum the members of those that pass (in the same order, so to the same bits).
        members.assign(1, {vi, cv::Point(x, y)});
        for (size_t i = seed.begin; i < seed.end; ++i) {
          const Candidate& m = row.candidates[i];
          // Merged by an earlier pixel here?
          if (!views[m.view].Used(m.x, m.y)) members.emplace_back(m.view, cv::Point(m.x, m.y));
        }
        const int count = static_cast<int>(members.size());
        if (count < o.min_views || count < std::ceil(o.min_view_share * seed.facing - 1e-9)) {
          continue;
        }
        Eigen::Vector3d sum_p = seed.p, sum_n = seed.n, sum_c = Eigen::Vector3d::Zero();
        std::vector<uint32_t> seen;
        seen.reserve(members.size());
        for (size_t i = 0; i < members.size(); ++i) {
          View& v = views[members[i].first];
          const cv::Point& pt = members[i].second;
          if (i > 0) {
            sum_p += point_of(v, pt.x, pt.y);
            sum_n += normal_of(v, pt.x, pt.y);
          }
          const cv::Vec3b c = v.color.at<cv::Vec3b>(pt);
          sum_c += Eigen::Vector3d(c[2], c[1], c[0]);
          v.MarkUsed(pt.x, pt.y);
          seen.push_back(v.index);
        }
        if (!in_subject(sum_p / count)) {
          ++outside_subject;
          continue;
        }
        visibility.push_back(std::move(seen));
        cloud.vertices.push_back((sum_p / count).cast<float>());
        const Eigen::Vector3d mean_n =
            sum_n.norm() > 0 ? sum_n.normalized() : Eigen::Vector3d(0, 0, 1);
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
  s.lookups = total_lookups;
  s.skipped_turned_away = total_skipped;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (cloud_out) *cloud_out = std::move(cloud);
  return s;
}

}  // namespace facemvs
