#include "facemvs/eval/geometry_metrics.h"

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Orthogonal_k_neighbor_search.h>
#include <CGAL/Search_traits_3.h>
#include <CGAL/Simple_cartesian.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <random>

#include "facemvs/core/error.h"
#include "facemvs/core/logging.h"
#include "facemvs/render/ray_caster.h"

namespace facemvs {
namespace {

using K = CGAL::Simple_cartesian<double>;
using Point = K::Point_3;
using Triangle = K::Triangle_3;
using TriangleIterator = std::vector<Triangle>::const_iterator;
using Primitive = CGAL::AABB_triangle_primitive<K, TriangleIterator>;
using AabbTree = CGAL::AABB_tree<CGAL::AABB_traits<K, Primitive>>;
using SearchTraits = CGAL::Search_traits_3<K>;
using NeighborSearch = CGAL::Orthogonal_k_neighbor_search<SearchTraits>;

Point ToCgal(const Eigen::Vector3d& p) { return Point(p.x(), p.y(), p.z()); }
Eigen::Vector3d ToEigen(const Point& p) { return {p.x(), p.y(), p.z()}; }

// Distances from points to a mesh surface (exact, through an AABB tree) or to a point cloud.
class SurfaceDistance {
 public:
  explicit SurfaceDistance(const TriangleMesh& mesh) {
    if (mesh.IsPointCloud()) {
      std::vector<Point> points;
      for (const auto& v : mesh.vertices) points.emplace_back(v.x(), v.y(), v.z());
      kd_tree_ = std::make_unique<NeighborSearch::Tree>(points.begin(), points.end());
      kd_tree_->build();
    } else {
      for (size_t f = 0; f < mesh.faces.size(); ++f) {
        const auto& t = mesh.faces[f];
        Triangle tri(ToCgal(mesh.vertices[t[0]].cast<double>()),
                     ToCgal(mesh.vertices[t[1]].cast<double>()),
                     ToCgal(mesh.vertices[t[2]].cast<double>()));
        if (tri.is_degenerate()) continue;
        triangles_.push_back(tri);
        face_ids_.push_back(static_cast<int>(f));
      }
      if (triangles_.empty()) ThrowError("The mesh has only degenerate faces.");
      tree_ = std::make_unique<AabbTree>(triangles_.cbegin(), triangles_.cend());
      tree_->build();
      tree_->accelerate_distance_queries();
      tree_->closest_point(Point(0, 0, 0));  // builds the lazy search structures now
    }
  }
  // Closest surface point of `p`; *face receives the mesh face (-1 for clouds).
  Eigen::Vector3d Closest(const Eigen::Vector3d& p, int* face = nullptr) const {
    if (kd_tree_) {
      NeighborSearch search(*kd_tree_, ToCgal(p), 1);
      if (face) *face = -1;
      return ToEigen(search.begin()->first);
    }
    const auto hit = tree_->closest_point_and_primitive(ToCgal(p));
    if (face) *face = face_ids_[hit.second - triangles_.cbegin()];
    return ToEigen(hit.first);
  }

 private:
  std::vector<Triangle> triangles_;
  std::vector<int> face_ids_;
  std::unique_ptr<AabbTree> tree_;
  std::unique_ptr<NeighborSearch::Tree> kd_tree_;
};

// Unit normal of a face of the mesh.
Eigen::Vector3d FaceNormal(const TriangleMesh& mesh, int face) {
  const auto& f = mesh.faces[face];
  return (mesh.vertices[f[1]] - mesh.vertices[f[0]])
      .cross(mesh.vertices[f[2]] - mesh.vertices[f[0]])
      .cast<double>()
      .normalized();
}

// The evaluation region on the reference surface.
class RegionTest {
 public:
  RegionTest(const TriangleMesh& reference, const SparseModel* cameras,
             const GeometryEvalOptions& options)
      : options_(options) {
    if (options.region == EvalRegion::kAll) return;
    if (!cameras || cameras->images.empty()) {
      ThrowError("The face evaluation region needs the capture's cameras; pass them, or use ",
                 "--region all.");
    }
    if (!EstimateCaptureFrame(*cameras, &center_, &forward_)) {
      ThrowError("The cameras' optical axes do not converge; the face region cannot be found ",
                 "(use --region all).");
    }
    caster_ = std::make_unique<RayCaster>(reference);
    for (const auto& [id, image] : cameras->images) {
      views_.push_back({cameras->CameraOf(image), image.cam_from_world, image.ProjectionCenter()});
    }
  }
  bool Contains(const Eigen::Vector3d& p, const Eigen::Vector3d& n) const {
    if (options_.region == EvalRegion::kAll) return true;
    const Eigen::Vector3d d = p - center_;
    if (d.dot(forward_) < std::cos(options_.face_cone_deg * M_PI / 180) * d.norm()) return false;
    int seen = 0;
    for (const View& v : views_) {
      const Eigen::Vector3d to_camera = v.center - p;
      if (n.dot(to_camera) <= 0) continue;
      const Eigen::Vector3d pc = v.cam_from_world * p;
      if (pc.z() <= 0) continue;
      const Eigen::Vector2d px = v.camera.Project(pc);
      if (px.x() < 0 || px.y() < 0 || px.x() >= v.camera.width || px.y() >= v.camera.height) {
        continue;
      }
      const Eigen::Vector3f origin = (p + 2e-4 * n).cast<float>();
      if (caster_->Occluded(origin, to_camera.cast<float>(), 0, 1)) continue;
      if (++seen >= options_.min_views) return true;
    }
    return false;
  }

 private:
  struct View {
    Camera camera;
    Rigid3d cam_from_world;
    Eigen::Vector3d center;
  };
  GeometryEvalOptions options_;
  Eigen::Vector3d center_, forward_;
  std::unique_ptr<RayCaster> caster_;
  std::vector<View> views_;
};

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  if (v.size() % 2) return v[mid];
  const double upper = v[mid];
  return 0.5 * (upper + *std::max_element(v.begin(), v.begin() + mid));
}

// Mean and median (mm) over the inliers, and the fraction below the threshold over all.
void Summarize(const std::vector<double>& d, const GeometryEvalOptions& o, double* mean_mm,
               double* median_mm, double* below) {
  std::vector<double> inliers;
  int64_t good = 0;
  for (double v : d) {
    if (v < o.outlier_m) inliers.push_back(v);
    if (v < o.threshold_m) ++good;
  }
  double sum = 0;
  for (double v : inliers) sum += v;
  *mean_mm = inliers.empty() ? 0 : 1000 * sum / inliers.size();
  *median_mm = 1000 * Median(inliers);
  *below = d.empty() ? 0 : static_cast<double>(good) / d.size();
}

}  // namespace

void GeometryEvalOptions::Check() const {
  if (!(sample_spacing_m > 0) || !(outlier_m > 0) || !(threshold_m > 0)) {
    ThrowError("Sample spacing, outlier and threshold distances must be positive.");
  }
  if (min_views < 1) ThrowError("min_views must be at least 1.");
  if (!(face_cone_deg > 0 && face_cone_deg <= 180)) ThrowError("face_cone_deg must be in (0, 180].");
}

nlohmann::json GeometryMetrics::ToJson(const GeometryEvalOptions& o) const {
  return {{"accuracy_mean_mm", accuracy_mean_mm},
          {"accuracy_median_mm", accuracy_median_mm},
          {"completeness_mean_mm", completeness_mean_mm},
          {"completeness_median_mm", completeness_median_mm},
          {"overall_mm", overall_mm},
          {"precision_1mm", precision},
          {"recall_1mm", recall},
          {"fscore_1mm", fscore},
          {"threshold_mm", 1000 * o.threshold_m},
          {"outlier_mm", 1000 * o.outlier_m},
          {"sample_spacing_mm", 1000 * o.sample_spacing_m},
          {"region", o.region == EvalRegion::kFace ? "face" : "all"},
          {"reference_samples", reference_samples},
          {"target_samples", target_samples}};
}

SurfaceSamples SampleSurface(const TriangleMesh& mesh, double spacing, uint32_t seed) {
  SurfaceSamples s;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uni(0, 1);
  const double density = 1.0 / (spacing * spacing);
  for (const auto& f : mesh.faces) {
    const Eigen::Vector3d a = mesh.vertices[f[0]].cast<double>();
    const Eigen::Vector3d b = mesh.vertices[f[1]].cast<double>();
    const Eigen::Vector3d c = mesh.vertices[f[2]].cast<double>();
    const Eigen::Vector3d cross = (b - a).cross(c - a);
    const double area = 0.5 * cross.norm();
    if (area <= 0) continue;
    const double expected = area * density;
    const int n = static_cast<int>(expected) + (uni(rng) < expected - std::floor(expected));
    const Eigen::Vector3d normal = cross.normalized();
    for (int i = 0; i < n; ++i) {
      const double r1 = std::sqrt(uni(rng)), r2 = uni(rng);
      s.points.push_back((1 - r1) * a + r1 * (1 - r2) * b + r1 * r2 * c);
      s.normals.push_back(normal);
    }
  }
  return s;
}

GeometryMetrics EvaluateGeometry(const TriangleMesh& reference, const TriangleMesh& target,
                                 const SparseModel* cameras, const GeometryEvalOptions& options) {
  options.Check();
  if (reference.faces.empty()) ThrowError("The reference must be a mesh with faces.");
  if (target.vertices.empty()) ThrowError("The reconstruction to evaluate is empty.");
  const RegionTest region(reference, cameras, options);

  // Reference samples in the region.
  const SurfaceSamples ref_all = SampleSurface(reference, options.sample_spacing_m, options.seed);
  std::vector<uint8_t> keep(ref_all.points.size());
#pragma omp parallel for schedule(dynamic, 4096)
  for (int64_t i = 0; i < static_cast<int64_t>(ref_all.points.size()); ++i) {
    keep[i] = region.Contains(ref_all.points[i], ref_all.normals[i]);
  }
  std::vector<Eigen::Vector3d> ref_points;
  for (size_t i = 0; i < keep.size(); ++i) {
    if (keep[i]) ref_points.push_back(ref_all.points[i]);
  }
  if (ref_points.empty()) ThrowError("No part of the reference lies in the evaluation region.");

  // Target samples (or points).
  std::vector<Eigen::Vector3d> target_points;
  if (target.IsPointCloud()) {
    for (const auto& v : target.vertices) target_points.push_back(v.cast<double>());
  } else {
    target_points = SampleSurface(target, options.sample_spacing_m, options.seed + 1).points;
  }

  const SurfaceDistance to_reference(reference);
  const SurfaceDistance to_target(target);

  // Accuracy: target samples whose closest reference point lies in the region.
  std::vector<double> accuracy(target_points.size(), -1);
#pragma omp parallel for schedule(dynamic, 1024)
  for (int64_t i = 0; i < static_cast<int64_t>(target_points.size()); ++i) {
    int face = -1;
    const Eigen::Vector3d q = to_reference.Closest(target_points[i], &face);
    const Eigen::Vector3d n = FaceNormal(reference, face);
    if (region.Contains(q, n)) accuracy[i] = (q - target_points[i]).norm();
  }
  accuracy.erase(std::remove(accuracy.begin(), accuracy.end(), -1.0), accuracy.end());

  std::vector<double> completeness(ref_points.size());
#pragma omp parallel for schedule(dynamic, 1024)
  for (int64_t i = 0; i < static_cast<int64_t>(ref_points.size()); ++i) {
    completeness[i] = (to_target.Closest(ref_points[i]) - ref_points[i]).norm();
  }

  GeometryMetrics m;
  m.reference_samples = static_cast<int64_t>(ref_points.size());
  m.target_samples = static_cast<int64_t>(accuracy.size());
  if (accuracy.empty()) {
    LogWarning("No part of the reconstruction lies near the evaluation region.");
  }
  Summarize(accuracy, options, &m.accuracy_mean_mm, &m.accuracy_median_mm, &m.precision);
  Summarize(completeness, options, &m.completeness_mean_mm, &m.completeness_median_mm, &m.recall);
  m.overall_mm = 0.5 * (m.accuracy_mean_mm + m.completeness_mean_mm);
  m.fscore = m.precision + m.recall > 0 ? 2 * m.precision * m.recall / (m.precision + m.recall) : 0;
  if (options.keep_missed) {
    for (size_t i = 0; i < ref_points.size(); ++i) {
      if (completeness[i] > options.threshold_m) m.missed.push_back(ref_points[i]);
    }
  }
  return m;
}

std::vector<double> DistancesToMesh(const TriangleMesh& reference, const TriangleMesh& target,
                                    const Sim3d& target_to_reference) {
  const SurfaceDistance surface(reference);
  std::vector<double> out(target.vertices.size());
  for (size_t i = 0; i < target.vertices.size(); ++i) {
    const Eigen::Vector3d p = target_to_reference * target.vertices[i].cast<double>();
    out[i] = (surface.Closest(p) - p).norm();
  }
  return out;
}

Sim3d AlignCameraCenters(const SparseModel& estimated, const SparseModel& truth) {
  std::map<std::string, Eigen::Vector3d> true_centers;
  for (const auto& [id, image] : truth.images) true_centers[image.name] = image.ProjectionCenter();
  std::vector<Eigen::Vector3d> src, dst;
  for (const auto& [id, image] : estimated.images) {
    auto it = true_centers.find(image.name);
    if (it == true_centers.end()) continue;
    src.push_back(image.ProjectionCenter());
    dst.push_back(it->second);
  }
  if (src.size() < 3) {
    ThrowError("Camera alignment needs at least 3 images present in both models (found ",
               src.size(), "); check that image names match.");
  }
  Eigen::Matrix3Xd s(3, src.size()), d(3, dst.size());
  for (size_t i = 0; i < src.size(); ++i) s.col(i) = src[i], d.col(i) = dst[i];
  return Sim3d::Estimate(s, d);
}

void TransformMesh(const Sim3d& sim, TriangleMesh* mesh) {
  for (auto& v : mesh->vertices) v = (sim * v.cast<double>()).cast<float>();
  const Eigen::Matrix3f r = sim.rotation.toRotationMatrix().cast<float>();
  for (auto& n : mesh->normals) n = r * n;
}

Sim3d RefineAlignmentToReference(const TriangleMesh& reference, const TriangleMesh& target,
                                 const SparseModel* cameras, const GeometryEvalOptions& options,
                                 double max_distance_m, int iterations) {
  options.Check();
  if (reference.faces.empty()) ThrowError("The reference must be a mesh with faces.");
  if (target.vertices.empty()) ThrowError("The reconstruction to evaluate is empty.");
  const RegionTest region(reference, cameras, options);
  std::vector<Eigen::Vector3d> points;
  if (target.IsPointCloud()) {
    // At most about 50,000 points, every k-th.
    const size_t step = std::max<size_t>(1, target.vertices.size() / 50000);
    for (size_t i = 0; i < target.vertices.size(); i += step) {
      points.push_back(target.vertices[i].cast<double>());
    }
  } else {
    points =
        SampleSurface(target, std::max(options.sample_spacing_m, 0.001), options.seed + 2).points;
  }
  const SurfaceDistance to_reference(reference);
  Sim3d total;
  for (int it = 0; it < iterations; ++it) {
    std::vector<Eigen::Vector3d> src(points.size()), dst(points.size()), nrm(points.size());
    std::vector<uint8_t> use(points.size(), 0);
#pragma omp parallel for schedule(dynamic, 1024)
    for (int64_t i = 0; i < static_cast<int64_t>(points.size()); ++i) {
      const Eigen::Vector3d p = total * points[i];
      int face = -1;
      const Eigen::Vector3d q = to_reference.Closest(p, &face);
      if ((q - p).norm() > max_distance_m) continue;
      const Eigen::Vector3d n = FaceNormal(reference, face);
      if (!region.Contains(q, n)) continue;
      src[i] = p;
      dst[i] = q;
      nrm[i] = n;
      use[i] = 1;
    }
    const int64_t n = std::count(use.begin(), use.end(), 1);
    if (n < 100) {
      ThrowError("ICP alignment: only ", n, " points lie within ", 1000 * max_distance_m,
                 " mm of the reference's evaluation region; align by cameras first.");
    }
    // Point-to-plane, linearised about the points' centroid: p -> p + ds p + w x p + t.
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    for (size_t i = 0; i < points.size(); ++i) {
      if (use[i]) centroid += src[i];
    }
    centroid /= static_cast<double>(n);
    Eigen::Matrix<double, 7, 7> a = Eigen::Matrix<double, 7, 7>::Zero();
    Eigen::Matrix<double, 7, 1> b = Eigen::Matrix<double, 7, 1>::Zero();
    for (size_t i = 0; i < points.size(); ++i) {
      if (!use[i]) continue;
      const Eigen::Vector3d p = src[i] - centroid;
      Eigen::Matrix<double, 7, 1> j;
      j << nrm[i].dot(p), p.cross(nrm[i]), nrm[i];
      const double r = nrm[i].dot(src[i] - dst[i]);
      a += j * j.transpose();
      b -= j * r;
    }
    const Eigen::Matrix<double, 7, 1> x = a.ldlt().solve(b);
    if (!x.allFinite()) ThrowError("ICP alignment: the surface does not fix the alignment.");
    Sim3d step;
    step.scale = 1 + x(0);
    const Eigen::Vector3d w = x.segment<3>(1);
    if (w.norm() > 0)
      step.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(w.norm(), w.normalized()));
    // About the centroid: p -> c + s R (p - c) + t.
    step.translation = centroid + x.tail<3>() - step.scale * (step.rotation * centroid);
    Sim3d next;
    next.scale = step.scale * total.scale;
    next.rotation = step.rotation * total.rotation;
    next.translation = step.scale * (step.rotation * total.translation) + step.translation;
    total = next;
    if (std::abs(x(0)) < 1e-7 && w.norm() < 1e-7 && x.tail<3>().norm() < 1e-8) break;
  }
  return total;
}

}  // namespace facemvs
