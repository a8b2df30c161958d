#include "facemvs/morph/fit.h"

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Simple_cartesian.h>

#include <Eigen/Dense>
#include <Eigen/IterativeLinearSolvers>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <random>
#include <set>

#include "facemvs/core/error.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/point_grid.h"
#include "fit_costs.h"

namespace facemvs {
namespace {

using Kernel = CGAL::Simple_cartesian<double>;
using CgalPoint = Kernel::Point_3;
using CgalTriangle = Kernel::Triangle_3;
using TriangleIterator = std::vector<CgalTriangle>::const_iterator;
using Primitive = CGAL::AABB_triangle_primitive<Kernel, TriangleIterator>;
using AabbTree = CGAL::AABB_tree<CGAL::AABB_traits<Kernel, Primitive>>;
using RowMatrix = internal::RowMatrix;

bool IsContour(int id) { return id <= 16; }

// The model restricted to the fitted modes, as x(c) = mean + basis c with c standardised.
struct LinearModel {
  Eigen::VectorXd mean;  // 3N
  RowMatrix basis;       // 3N x P, rows contiguous so a vertex's rows are cheap to combine
  int identity = 0, expression = 0;
  int P() const { return identity + expression; }
};

LinearModel MakeLinearModel(const MorphableModel& m, const FitOptions& o) {
  LinearModel l;
  l.identity = std::min(o.identity_modes, m.NumIdentityModes());
  l.expression = std::min(o.expression_modes, m.NumExpressionModes());
  l.mean = m.shape_mean.cast<double>();
  if (l.expression > 0 && m.expression_mean.size() == l.mean.size()) {
    l.mean += m.expression_mean.cast<double>();
  }
  l.basis.resize(l.mean.size(), l.P());
  for (int j = 0; j < l.identity; ++j) {
    l.basis.col(j) = m.shape_basis.col(j).cast<double>() * std::sqrt(double(m.shape_variance[j]));
  }
  for (int j = 0; j < l.expression; ++j) {
    l.basis.col(l.identity + j) =
        m.expression_basis.col(j).cast<double>() * std::sqrt(double(m.expression_variance[j]));
  }
  return l;
}

// The triangles data may be matched to, and the region's border (matches there would pull the
// border towards data that belongs to ears, neck or hair).
struct Region {
  std::vector<int> faces;
  std::vector<int> vertices;
  std::vector<bool> border_face;
  std::vector<std::vector<int>> neighbours;  // per vertex of `vertices`, indices into it
};

// The model's region `name` (else "face", else the whole model) as per-vertex flags.
std::vector<uint8_t> RegionVertices(const MorphableModel& m, const std::string& name) {
  std::string use = name;
  if (!m.regions.count(use)) use = m.regions.count("face") ? "face" : "";
  std::vector<uint8_t> in(m.NumVertices());
  for (int v = 0; v < m.NumVertices(); ++v) in[v] = use.empty() || m.InRegion(use, v);
  return in;
}

Region MakeRegion(const MorphableModel& m, const std::vector<uint8_t>& in) {
  Region r;
  std::map<std::pair<int, int>, int> edge_count;
  for (size_t f = 0; f < m.faces.size(); ++f) {
    const auto& t = m.faces[f];
    if (!in[t[0]] || !in[t[1]] || !in[t[2]]) continue;
    r.faces.push_back(static_cast<int>(f));
    for (int k = 0; k < 3; ++k) {
      const int a = t[k], b = t[(k + 1) % 3];
      ++edge_count[{std::min(a, b), std::max(a, b)}];
    }
  }
  std::set<int> border_vertices;
  for (const auto& [e, n] : edge_count) {
    if (n == 1) border_vertices.insert(e.first), border_vertices.insert(e.second);
  }
  std::map<int, int> index;
  for (int f : r.faces) {
    const auto& t = m.faces[f];
    bool border = false;
    for (int k = 0; k < 3; ++k) {
      border |= border_vertices.count(t[k]) > 0;
      if (!index.count(t[k])) {
        index[t[k]] = static_cast<int>(r.vertices.size());
        r.vertices.push_back(t[k]);
      }
    }
    r.border_face.push_back(border);
  }
  std::vector<std::set<int>> nb(r.vertices.size());
  for (int f : r.faces) {
    const auto& t = m.faces[f];
    for (int k = 0; k < 3; ++k) {
      nb[index[t[k]]].insert(index[t[(k + 1) % 3]]);
      nb[index[t[(k + 1) % 3]]].insert(index[t[k]]);
    }
  }
  for (const auto& s : nb) r.neighbours.emplace_back(s.begin(), s.end());
  return r;
}

Eigen::Vector3d Vertex(const Eigen::VectorXd& shape, int v) { return shape.segment<3>(3 * v); }

// A data point matched to the model surface: triangle `face` at barycentric `bary`, with the
// model normal there; `y` is the point in the model frame.
struct Match {
  int point = 0;
  int face = 0;
  Eigen::Vector3d bary, normal, y;
  double distance = 0;
};

class SurfaceIndex {
 public:
  SurfaceIndex(const MorphableModel& m, const Region& region, const Eigen::VectorXd& shape)
      : m_(m), region_(region), shape_(shape) {
    for (int f : region.faces) {
      const auto& t = m.faces[f];
      const auto p = [&](int v) {
        const Eigen::Vector3d x = Vertex(shape, v);
        return CgalPoint(x.x(), x.y(), x.z());
      };
      triangles_.emplace_back(p(t[0]), p(t[1]), p(t[2]));
    }
    tree_.insert(triangles_.begin(), triangles_.end());
    tree_.accelerate_distance_queries();
  }

  // Closest point on the region; false when the region is empty.
  bool Closest(const Eigen::Vector3d& y, Match* match, bool* border) const {
    if (triangles_.empty()) return false;
    const auto hit = tree_.closest_point_and_primitive(CgalPoint(y.x(), y.y(), y.z()));
    const int local = static_cast<int>(hit.second - triangles_.begin());
    const auto& t = m_.faces[region_.faces[local]];
    const Eigen::Vector3d a = Vertex(shape_, t[0]), b = Vertex(shape_, t[1]),
                          c = Vertex(shape_, t[2]);
    const Eigen::Vector3d q(hit.first.x(), hit.first.y(), hit.first.z());
    // Barycentric coordinates of q in (a, b, c).
    const Eigen::Vector3d v0 = b - a, v1 = c - a, v2 = q - a;
    const double d00 = v0.dot(v0), d01 = v0.dot(v1), d11 = v1.dot(v1), d20 = v2.dot(v0),
                 d21 = v2.dot(v1);
    const double denom = d00 * d11 - d01 * d01;
    double wb = 0, wc = 0;
    if (std::abs(denom) > 1e-30) {
      wb = (d11 * d20 - d01 * d21) / denom;
      wc = (d00 * d21 - d01 * d20) / denom;
    }
    match->face = region_.faces[local];
    match->bary = Eigen::Vector3d(1 - wb - wc, wb, wc);
    match->normal = v0.cross(v1).normalized();
    match->y = y;
    match->distance = (q - y).norm();
    *border = region_.border_face[local];
    return true;
  }

 private:
  const MorphableModel& m_;
  const Region& region_;
  const Eigen::VectorXd& shape_;
  std::vector<CgalTriangle> triangles_;
  AabbTree tree_;
};

// Matches of the data points (model frame) against the current surface.
std::vector<Match> FindMatches(const MorphableModel& m, const Region& region,
                               const Eigen::VectorXd& shape, const std::vector<Eigen::Vector3d>& y,
                               const std::vector<Eigen::Vector3d>& normals, const FitOptions& o) {
  const SurfaceIndex index(m, region, shape);
  const double cos_max = std::cos(o.max_normal_deg * M_PI / 180);
  std::vector<Match> out;
  for (size_t i = 0; i < y.size(); ++i) {
    Match match;
    bool border = false;
    if (!index.Closest(y[i], &match, &border)) break;
    if (border || match.distance > o.max_correspondence) continue;
    // Model normals point out of the head; data normals may point either way only when
    // unknown (zero).
    if (normals[i].norm() > 0.5 && normals[i].dot(match.normal) < cos_max) continue;
    match.point = static_cast<int>(i);
    out.push_back(match);
  }
  return out;
}

void PoseFromSim(const Sim3d& model_from_world, double* pose) {
  const Eigen::AngleAxisd aa(model_from_world.rotation);
  const Eigen::Vector3d v = aa.angle() * aa.axis();
  for (int i = 0; i < 3; ++i) pose[i] = v[i], pose[3 + i] = model_from_world.translation[i];
  pose[6] = std::log(model_from_world.scale);
}

Sim3d SimFromPose(const double* pose) {
  Sim3d s;
  const Eigen::Vector3d v(pose[0], pose[1], pose[2]);
  const double angle = v.norm();
  s.rotation = angle > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, v / angle))
                         : Eigen::Quaterniond::Identity();
  s.translation = Eigen::Vector3d(pose[3], pose[4], pose[5]);
  s.scale = std::exp(pose[6]);
  return s;
}

// RANSAC over minimal sets of non-contour landmarks, then Umeyama on all inliers.
Sim3d InitialSimilarity(const std::vector<Landmark3D>& landmarks, const LinearModel& lm,
                        const MorphableModel& m, const FitOptions& o, int* inliers_out) {
  std::vector<int> usable;
  for (size_t i = 0; i < landmarks.size(); ++i) {
    if (!IsContour(landmarks[i].id)) usable.push_back(static_cast<int>(i));
  }
  const auto model_point = [&](int i) {
    return Vertex(lm.mean, m.landmarks_ibug68[landmarks[i].id]);
  };
  const auto estimate = [&](const std::vector<int>& ids) {
    Eigen::Matrix3Xd src(3, ids.size()), dst(3, ids.size());
    for (size_t k = 0; k < ids.size(); ++k) {
      src.col(k) = landmarks[ids[k]].point;
      dst.col(k) = model_point(ids[k]);
    }
    return Sim3d::Estimate(src, dst);  // model_from_world
  };
  const auto inliers_of = [&](const Sim3d& s) {
    std::vector<int> in;
    for (size_t i = 0; i < landmarks.size(); ++i) {
      const double limit = o.ransac_inlier * (IsContour(landmarks[i].id) ? 2 : 1);
      if ((s * landmarks[i].point - model_point(static_cast<int>(i))).norm() < limit) {
        in.push_back(static_cast<int>(i));
      }
    }
    return in;
  };
  std::mt19937 rng(o.seed);
  std::vector<int> best;
  for (int it = 0; it < o.ransac_iterations; ++it) {
    std::vector<int> sample;
    std::sample(usable.begin(), usable.end(), std::back_inserter(sample), 4, rng);
    const Sim3d s = estimate(sample);
    if (!(s.scale > 0) || !std::isfinite(s.scale)) continue;
    std::vector<int> in = inliers_of(s);
    if (in.size() > best.size()) best = std::move(in);
  }
  if (best.size() < 6) {
    ThrowError("fit: the 3D landmarks do not agree with the face model (", best.size(),
               " consistent of ", landmarks.size(), "); check landmarks3d.txt.");
  }
  Sim3d s = estimate(best);
  best = inliers_of(s);  // one refinement on the inliers of the refit
  if (best.size() >= 6) s = estimate(best);
  *inliers_out = static_cast<int>(best.size());
  return s;
}

auto VertexRows(const LinearModel& lm, int v) { return lm.basis.middleRows(3 * v, 3); }

}  // namespace

void FitOptions::Check() const {
  if (identity_modes < 0 || expression_modes < 0) ThrowError("Mode counts must not be negative.");
  if (!(landmark_sigma > 0 && contour_sigma > 0 && point_sigma > 0 && point_robust > 0 &&
        max_correspondence > 0 && max_normal_deg > 0 && coefficient_prior >= 0)) {
    ThrowError("Fit noise levels and tolerances must be positive.");
  }
  if (outer_iterations < 1 || max_points < 0 || nonrigid_iterations < 0) {
    ThrowError("Fit iteration counts must be positive.");
  }
  if (ransac_iterations < 1 || !(ransac_inlier > 0)) ThrowError("RANSAC settings must be positive.");
}

void RegularizeOptions::Check() const {
  if (!(max_distance > 0 && support_radius > 0 && sample_spacing > 0 &&
        max_fill_distance > support_radius && rim_radius >= 0 &&
        max_outlier_distance > max_distance)) {
    ThrowError("Regularization distances must be positive, the fill distance above the support "
               "radius and the outlier distance above the drop distance.");
  }
  if (!(fill_forehead >= 0 && fill_forehead <= 1)) {
    ThrowError("The forehead fill height must be 0 to 1 (a fraction of the nasion-to-chin ",
               "distance).");
  }
}

FitResult FitMorphableModel(const MorphableModel& m, const FitInput& input, const FitOptions& o) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  if (m.landmarks_ibug68.size() != 68) {
    ThrowError("fit: the face model has no 68 landmark vertices (landmarks/ibug68).");
  }
  for (const Landmark3D& l : input.landmarks) {
    if (l.id < 0 || l.id >= 68) {
      ThrowError("fit: landmark id ", l.id, " is out of range (0-67).");
    }
  }
  int usable = 0;
  for (const Landmark3D& l : input.landmarks) usable += IsContour(l.id) ? 0 : 1;
  if (usable < 6) {
    ThrowError("fit: ", usable, " 3D landmarks of eyes, nose and mouth (ids 17-67); at least 6 ",
               "are needed. Run 'facemvs landmarks' on more views.");
  }
  const LinearModel lm = MakeLinearModel(m, o);
  const Region region = MakeRegion(m, RegionVertices(m, o.region));
  FitResult result;
  result.region_vertices = region.vertices;
  result.region = o.region;
  Sim3d model_from_world;
  std::vector<bool> landmark_used(input.landmarks.size(), true);
  if (input.initial_world_from_model) {
    model_from_world = input.initial_world_from_model->Inverse();
    result.landmark_inliers = static_cast<int>(input.landmarks.size());
  } else {
    model_from_world = InitialSimilarity(input.landmarks, lm, m, o, &result.landmark_inliers);
  }
  for (size_t i = 0; i < input.landmarks.size() && !input.initial_world_from_model; ++i) {
    const Eigen::Vector3d d = model_from_world * input.landmarks[i].point -
                              Vertex(lm.mean, m.landmarks_ibug68[input.landmarks[i].id]);
    landmark_used[i] = d.norm() < o.ransac_inlier * (IsContour(input.landmarks[i].id) ? 3 : 2);
  }

  // The solver works on world points relative to the landmarks' centroid: with the world
  // origin a metre away, log scale and translation would be nearly collinear and the
  // Gauss-Newton steps distorted by the lever arm.
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  for (const Landmark3D& l : input.landmarks) origin += l.point / input.landmarks.size();
  std::vector<Eigen::Vector3d> landmark_points;
  for (const Landmark3D& l : input.landmarks) landmark_points.push_back(l.point - origin);
  Sim3d model_from_centred = model_from_world;
  model_from_centred.translation = model_from_world * origin;

  // Data points: a uniform subsample, centred world frame.
  std::vector<Eigen::Vector3d> points, point_normals;
  const size_t n_all = input.points.vertices.size();
  const size_t stride = o.max_points > 0 && n_all > static_cast<size_t>(o.max_points)
                            ? (n_all + o.max_points - 1) / o.max_points
                            : 1;
  for (size_t i = 0; o.max_points > 0 && i < n_all; i += stride) {
    points.push_back(input.points.vertices[i].cast<double>() - origin);
    point_normals.push_back(input.points.HasNormals()
                                ? Eigen::Vector3d(input.points.normals[i].cast<double>())
                                : Eigen::Vector3d::Zero());
  }

  double pose[internal::kPoseSize];
  PoseFromSim(model_from_centred, pose);
  Eigen::VectorXd c = Eigen::VectorXd::Zero(lm.P());
  for (int i = 0; i < std::min<int>(lm.identity, input.initial_identity.size()); ++i) {
    c[i] = input.initial_identity[i];
  }
  for (int i = 0; i < std::min<int>(lm.expression, input.initial_expression.size()); ++i) {
    c[lm.identity + i] = input.initial_expression[i];
  }
  std::unique_ptr<ceres::Problem> last_problem;
  std::unique_ptr<internal::ProjectedFit> projected;
  // The sigmas are metric at the landmarks' scale (a property of the data, not of the start);
  // the projection keeps residuals in the world frame.
  int unused_inliers = 0;
  const double scale_ref =
      1 / (input.initial_world_from_model
               ? InitialSimilarity(input.landmarks, lm, m, o, &unused_inliers).scale
               : model_from_world.scale);
  // Iteration 0 fits the landmarks alone: they fix where the face is and how large, which
  // the point-to-plane terms (blind to sliding along the surface) then leave alone.
  const bool warm = input.initial_identity.size() > 0;
  double previous_cost = 0;
  for (int outer = warm ? 1 : 0; outer <= o.outer_iterations; ++outer) {
    const Eigen::VectorXd shape = lm.mean + lm.basis * c;
    const Sim3d current = SimFromPose(pose);
    std::vector<Eigen::Vector3d> y(points.size()), ny(points.size());
    for (size_t i = 0; i < points.size(); ++i) {
      y[i] = current * points[i];
      ny[i] = current.rotation * point_normals[i];
    }
    // The first two point iterations, far from the answer, run on a third of the points.
    std::vector<Match> matches;
    if (outer > 0) {
      const int step = outer <= 2 ? 3 : 1;
      std::vector<Eigen::Vector3d> ys, nys;
      std::vector<int> index;
      for (size_t i = 0; i < y.size(); i += step) {
        ys.push_back(y[i]), nys.push_back(ny[i]), index.push_back(static_cast<int>(i));
      }
      matches = FindMatches(m, region, shape, ys, nys, o);
      for (Match& match : matches) match.point = index[match.point];
    }
    result.correspondences = static_cast<int>(matches.size());

    // Rows of landmarks and matches; Huber weights from the current residuals (IRLS).
    const Eigen::VectorXd c_now = c;
    int rows = 0;
    for (size_t i = 0; i < input.landmarks.size(); ++i) rows += landmark_used[i] ? 3 : 0;
    rows += static_cast<int>(matches.size());
    RowMatrix a(rows, lm.P()), n(rows, 3), world(rows, 3);
    Eigen::VectorXd b(rows), w(rows);
    int r = 0;
    for (size_t i = 0; i < input.landmarks.size(); ++i) {
      if (!landmark_used[i]) continue;
      const Landmark3D& l = input.landmarks[i];
      const int v = m.landmarks_ibug68[l.id];
      const double sigma = IsContour(l.id) ? o.contour_sigma : o.landmark_sigma;
      const double e = (Vertex(shape, v) - current * landmark_points[i]).norm() / sigma;
      const double huber = e <= 2 ? 1 : std::sqrt(2 / e);
      a.middleRows(r, 3) = VertexRows(lm, v);
      b.segment<3>(r) = Vertex(lm.mean, v);
      n.middleRows(r, 3) = RowMatrix::Identity(3, 3);
      for (int k = 0; k < 3; ++k) {
        world.row(r + k) = landmark_points[i].transpose();
        w[r + k] = huber / sigma;
      }
      r += 3;
    }
    for (const Match& match : matches) {
      const auto& t = m.faces[match.face];
      a.row(r).setZero();
      b[r] = 0;
      for (int k = 0; k < 3; ++k) {
        const auto rows3 = VertexRows(lm, t[k]);
        for (int axis = 0; axis < 3; ++axis) {
          a.row(r).noalias() += (match.bary[k] * match.normal[axis]) * rows3.row(axis);
        }
        b[r] += match.bary[k] * match.normal.dot(Vertex(lm.mean, t[k]));
      }
      n.row(r) = match.normal.transpose();
      world.row(r) = points[match.point].transpose();
      const double e = std::abs(a.row(r).dot(c_now) + b[r] - match.normal.dot(match.y));
      w[r] = (e <= o.point_robust ? 1 : std::sqrt(o.point_robust / e)) / o.point_sigma;
      ++r;
    }
    projected = std::make_unique<internal::ProjectedFit>(a, b, n, std::move(world), w,
                                                         o.coefficient_prior, scale_ref);
    auto problem = std::make_unique<ceres::Problem>();
    problem->AddResidualBlock(internal::ProjectedPoseCost::Create(projected.get()), nullptr, pose);
    if (o.marginalize) {
      problem->AddResidualBlock(internal::OccamCost::Create(projected.get()), nullptr, pose);
    }
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_QR;
    so.max_num_iterations = 20;
    so.num_threads = 2;
    so.logging_type = ceres::SILENT;
    so.function_tolerance = 1e-9;
    ceres::Solver::Summary summary;
    ceres::Solve(so, problem.get(), &summary);
    if (!summary.IsSolutionUsable()) {
      ThrowError("fit: the solver failed (", summary.message, ").");
    }
    {
      Eigen::VectorXd e;
      projected->Error(pose, &e, nullptr);
      c = projected->Coefficients(pose, e);
    }
    last_problem = std::move(problem);
    // Converged: the correspondences no longer change the answer.
    const double change = std::abs(summary.final_cost - previous_cost) / std::max(1.0, summary.final_cost);
    previous_cost = summary.final_cost;
    if (outer >= 2 && change < o.outer_tolerance) break;
  }

  result.identity = c.head(lm.identity);
  result.expression = c.tail(lm.expression);
  const Eigen::VectorXd shape = lm.mean + lm.basis * c;
  result.shape = shape.cast<float>();
  model_from_centred = SimFromPose(pose);
  model_from_world = model_from_centred;
  model_from_world.translation = model_from_centred.translation - model_from_centred.scale * (model_from_centred.rotation * origin);
  result.world_from_model = model_from_world.Inverse();

  // Residual statistics and the scale's uncertainty (covariance of log scale, scaled by the
  // reduced chi-square so that it reflects the residuals actually seen).
  {
    double sq = 0;
    int n = 0;
    for (size_t i = 0; i < input.landmarks.size(); ++i) {
      if (!landmark_used[i]) continue;
      sq += (model_from_world * input.landmarks[i].point -
             Vertex(shape, m.landmarks_ibug68[input.landmarks[i].id])).squaredNorm();
      ++n;
    }
    result.landmark_rms = n ? std::sqrt(sq / n) : 0;
    // Marginal information on the pose: the projected residual's total Jacobian (through
    // the optimal coefficients), so the scale's spread includes its trade against face size.
    Eigen::VectorXd residual;
    RowMatrix jacobian;
    projected->Residual(pose, &residual, &jacobian, true);
    const Eigen::MatrixXd info = jacobian.transpose() * jacobian;
    const Eigen::MatrixXd cov = info.ldlt().solve(Eigen::MatrixXd::Identity(7, 7));
    const int dof = std::max(1, projected->m() - projected->P() - internal::kPoseSize);
    const double chi2 = residual.squaredNorm() / dof;
    // scale = 1 / exp(ls): d scale = scale * d ls.
    result.scale_stddev =
        result.world_from_model.scale * std::sqrt(std::max(0.0, cov(6, 6)) * std::max(1.0, chi2));
  }
  std::vector<Eigen::Vector3d> y(points.size()), ny(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    y[i] = model_from_centred * points[i];
    ny[i] = model_from_centred.rotation * point_normals[i];
  }
  const auto point_rms = [&](const Eigen::VectorXd& s) {
    const std::vector<Match> matches = FindMatches(m, region, s, y, ny, o);
    double sq = 0;
    for (const Match& match : matches) sq += match.distance * match.distance;
    return matches.empty() ? 0.0 : std::sqrt(sq / matches.size());
  };
  result.point_rms = point_rms(shape);

  // Non-rigid refinement: offsets of region vertices, data term point-to-plane, Laplacian of
  // the offsets for smoothness and a weak pull to zero, solved as a sparse linear least
  // squares problem with Huber weights (IRLS) per correspondence update.
  Eigen::VectorXd refined = shape;
  if (o.nonrigid && !points.empty() && o.nonrigid_iterations > 0) {
    const int nr = static_cast<int>(region.vertices.size());
    std::vector<int> local(m.NumVertices(), -1);
    for (int i = 0; i < nr; ++i) local[region.vertices[i]] = i;
    Eigen::VectorXd offsets = Eigen::VectorXd::Zero(3 * nr);
    // Conjugate gradients warm-started from the previous offsets: the damping keeps the
    // system well conditioned, and a direct factorisation costs ten times more here.
    Eigen::ConjugateGradient<Eigen::SparseMatrix<double>, Eigen::Lower | Eigen::Upper> solver;
    solver.setTolerance(1e-6);
    solver.setMaxIterations(500);
    for (int it = 0; it < o.nonrigid_iterations; ++it) {
      const std::vector<Match> matches = FindMatches(m, region, refined, y, ny, o);
      if (matches.empty()) break;
      const double w_data = 1 / o.point_sigma;
      const double density = std::sqrt(std::max(1.0, double(matches.size()) / nr));
      const double w_smooth = o.nonrigid_smoothness * w_data * density;
      const double w_damp = o.nonrigid_damping * w_data * density;
      std::vector<Eigen::Triplet<double>> triplets;
      std::vector<double> rhs;
      int row = 0;
      for (const Match& match : matches) {
        const auto& t = m.faces[match.face];
        double base = 0;
        for (int k = 0; k < 3; ++k) base += match.bary[k] * match.normal.dot(Vertex(shape, t[k]));
        double current = base;
        for (int k = 0; k < 3; ++k) {
          current += match.bary[k] * match.normal.dot(offsets.segment<3>(3 * local[t[k]]));
        }
        const double r = std::abs(current - match.normal.dot(match.y));
        const double huber = r <= o.point_robust ? 1.0 : std::sqrt(o.point_robust / r);
        const double w = w_data * huber;
        for (int k = 0; k < 3; ++k) {
          for (int axis = 0; axis < 3; ++axis) {
            triplets.emplace_back(row, 3 * local[t[k]] + axis, w * match.bary[k] * match.normal[axis]);
          }
        }
        rhs.push_back(w * (match.normal.dot(match.y) - base));
        ++row;
      }
      for (int i = 0; i < nr; ++i) {
        const auto& nb = region.neighbours[i];
        for (int axis = 0; axis < 3; ++axis) {
          triplets.emplace_back(row, 3 * i + axis, w_smooth);
          for (int j : nb) triplets.emplace_back(row, 3 * j + axis, -w_smooth / nb.size());
          rhs.push_back(0);
          ++row;
          triplets.emplace_back(row, 3 * i + axis, w_damp);
          rhs.push_back(0);
          ++row;
        }
      }
      Eigen::SparseMatrix<double> a(row, 3 * nr);
      a.setFromTriplets(triplets.begin(), triplets.end());
      const Eigen::Map<const Eigen::VectorXd> b(rhs.data(), row);
      const Eigen::SparseMatrix<double> ata = a.transpose() * a;
      solver.compute(ata);
      offsets = solver.solveWithGuess(a.transpose() * b, offsets);
      refined = shape;
      for (int i = 0; i < nr; ++i) refined.segment<3>(3 * region.vertices[i]) += offsets.segment<3>(3 * i);
    }
  }
  result.refined_shape = refined.cast<float>();
  result.refined_point_rms = point_rms(refined);
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

TriangleMesh FittedWorldMesh(const MorphableModel& model, const FitResult& fit, bool refined) {
  TriangleMesh mesh = model.ToMesh(refined ? fit.refined_shape : fit.shape);
  for (auto& v : mesh.vertices) v = (fit.world_from_model * v.cast<double>()).cast<float>();
  mesh.ComputeVertexNormals();
  return mesh;
}

TriangleMesh RegularizeCloud(const MorphableModel& m, const FitResult& fit,
                             const TriangleMesh& cloud, const RegularizeOptions& o,
                             RegularizeSummary* summary) {
  o.Check();
  const Sim3d model_from_world = fit.world_from_model.Inverse();
  const Eigen::VectorXd shape = fit.refined_shape.cast<double>();
  // Holes are filled on the fitted region and the forehead above it, where the region's
  // surface agrees with the data around the hole; outliers are judged against the same.
  std::vector<uint8_t> fill = RegionVertices(m, fit.region);
  if (o.fill_forehead > 0) {
    const std::vector<uint8_t> forehead = ForeheadVertices(m, fit.refined_shape, o.fill_forehead);
    for (size_t v = 0; v < fill.size(); ++v) fill[v] |= forehead[v];
  }
  const Region fill_region = MakeRegion(m, fill);
  const SurfaceIndex fill_index(m, fill_region, shape);
  RegularizeSummary s;
  s.input_points = static_cast<int64_t>(cloud.vertices.size());
  TriangleMesh out;
  const bool colors = cloud.HasColors(), normals = cloud.HasNormals();
  std::vector<Eigen::Vector3d> kept_model;
  std::vector<double> kept_residual;  // to the fill region's surface (inf: off it)
  for (size_t i = 0; i < cloud.vertices.size(); ++i) {
    const Eigen::Vector3d y = model_from_world * cloud.vertices[i].cast<double>();
    Match match;
    bool border = false;
    const bool on_region = fill_index.Closest(y, &match, &border) && !border;
    if (on_region && match.distance > o.max_distance && match.distance < o.max_outlier_distance) {
      // Near the fitted face but off its surface: an outlier the prior rules out. Points
      // farther away belong to hair, ears or shoulders, which the model does not describe.
      ++s.dropped;
      s.kept.push_back(false);
      continue;
    }
    out.vertices.push_back(cloud.vertices[i]);
    if (normals) out.normals.push_back(cloud.normals[i]);
    if (colors) out.colors.push_back(cloud.colors[i]);
    out.prior.push_back(0);
    s.kept.push_back(true);
    kept_model.push_back(y);
    kept_residual.push_back(on_region ? match.distance : std::numeric_limits<double>::infinity());
  }
  // Samples of the fitted region without fused support within the radius but near enough to
  // the data to be a hole; a prior point takes the colour of the nearest fused point.
  const PointGrid grid(kept_model, o.support_radius);
  // The distance to the hole's rim on cells a sixth of the fill distance: a few thousand
  // cells per query however wide the fill.
  const double far_cell = std::max(o.support_radius, o.max_fill_distance / 6);
  const PointGrid far_grid(kept_model, far_cell);
  const int far_rings = static_cast<int>(std::ceil(o.max_fill_distance / far_cell));
  // The rim's agreement with the model: the nearest fused point's residual, or the median
  // over the points within rim_radius of it.
  std::vector<double> rim_residual(kept_model.size(), -1);
  const auto RimResidual = [&](int i) {
    if (o.rim_radius == 0) return kept_residual[i];
    if (rim_residual[i] < 0) {
      std::vector<double> around;
      grid.Within(kept_model[i], o.rim_radius, [&](int j) { around.push_back(kept_residual[j]); });
      std::nth_element(around.begin(), around.begin() + around.size() / 2, around.end());
      rim_residual[i] = around[around.size() / 2];  // holds i itself
    }
    return rim_residual[i];
  };
  const TriangleMesh world = FittedWorldMesh(m, fit, true);
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(0, 1);
  for (size_t k = 0; k < fill_region.faces.size(); ++k) {
    if (fill_region.border_face[k]) continue;
    const auto& t = m.faces[fill_region.faces[k]];
    const Eigen::Vector3d a = Vertex(shape, t[0]), b = Vertex(shape, t[1]), c = Vertex(shape, t[2]);
    const double area = 0.5 * (b - a).cross(c - a).norm();
    const double expected = area / (o.sample_spacing * o.sample_spacing);
    int n = static_cast<int>(expected);
    if (u(rng) < expected - n) ++n;
    for (int j = 0; j < n; ++j) {
      double r1 = u(rng), r2 = u(rng);
      if (r1 + r2 > 1) r1 = 1 - r1, r2 = 1 - r2;
      const Eigen::Vector3d p = a + r1 * (b - a) + r2 * (c - a);
      double distance = 0;
      if (grid.Nearest(p, 1, &distance) >= 0 && distance < o.support_radius) continue;
      const int nearest = far_grid.Nearest(p, far_rings, &distance);
      if (nearest < 0 || distance > o.max_fill_distance ||
          RimResidual(nearest) > o.max_rim_residual) {
        continue;
      }
      out.vertices.push_back((fit.world_from_model * p).cast<float>());
      if (normals) {
        const Eigen::Vector3f n0 = world.normals[t[0]] * static_cast<float>(1 - r1 - r2) +
                                   world.normals[t[1]] * static_cast<float>(r1) +
                                   world.normals[t[2]] * static_cast<float>(r2);
        out.normals.push_back(n0.normalized());
      }
      if (colors) {
        out.colors.push_back(out.colors[nearest]);
      }
      out.prior.push_back(1);
      ++s.added;
    }
  }
  s.output_points = static_cast<int64_t>(out.vertices.size());
  if (summary) *summary = s;
  return out;
}

}  // namespace facemvs
