#include "facemvs/texture/atlas.h"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Polygon_mesh_processing/measure.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/Surface_mesh_parameterization/LSCM_parameterizer_3.h>
#include <CGAL/Surface_mesh_parameterization/parameterize.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <unordered_map>

#include "facemvs/core/error.h"
#include "facemvs/core/logging.h"

namespace facemvs {
namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using SurfaceMesh = CGAL::Surface_mesh<Kernel::Point_3>;
namespace SMP = CGAL::Surface_mesh_parameterization;

uint64_t EdgeKey(int a, int b) {
  if (a > b) std::swap(a, b);
  return (static_cast<uint64_t>(a) << 32) | static_cast<uint32_t>(b);
}

// Neighbours across manifold edges (edges shared by exactly two faces).
std::vector<std::vector<int>> FaceNeighbours(const TriangleMesh& mesh) {
  std::unordered_map<uint64_t, std::vector<int>> edge_faces;
  edge_faces.reserve(mesh.faces.size() * 2);
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      edge_faces[EdgeKey(mesh.faces[f][k], mesh.faces[f][(k + 1) % 3])].push_back(static_cast<int>(f));
    }
  }
  std::vector<std::vector<int>> neighbours(mesh.faces.size());
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const auto& fs = edge_faces[EdgeKey(mesh.faces[f][k], mesh.faces[f][(k + 1) % 3])];
      if (fs.size() == 2) neighbours[f].push_back(fs[0] == static_cast<int>(f) ? fs[1] : fs[0]);
    }
  }
  return neighbours;
}

// Connected components of `faces` (a subset) with equal labels.
std::vector<std::vector<int>> Components(const std::vector<int>& faces,
                                         const std::vector<std::vector<int>>& neighbours,
                                         const std::vector<int>& label) {
  std::unordered_map<int, int> member;  // face -> position in `faces`
  for (size_t i = 0; i < faces.size(); ++i) member[faces[i]] = static_cast<int>(i);
  std::vector<char> seen(faces.size(), 0);
  std::vector<std::vector<int>> out;
  for (size_t i = 0; i < faces.size(); ++i) {
    if (seen[i]) continue;
    std::vector<int> comp, stack{faces[i]};
    seen[i] = 1;
    while (!stack.empty()) {
      const int f = stack.back();
      stack.pop_back();
      comp.push_back(f);
      for (int g : neighbours[f]) {
        const auto it = member.find(g);
        if (it == member.end() || seen[it->second] || label[g] != label[f]) continue;
        seen[it->second] = 1;
        stack.push_back(g);
      }
    }
    std::sort(comp.begin(), comp.end());
    out.push_back(std::move(comp));
  }
  return out;
}

// One boundary loop, Euler characteristic 1, no edge with more than two faces, no vertex
// where two boundary loops touch.
bool IsDisc(const TriangleMesh& mesh, const std::vector<int>& faces) {
  std::unordered_map<uint64_t, int> edge_count;
  std::unordered_map<int, int> vertex;
  for (int f : faces) {
    for (int k = 0; k < 3; ++k) {
      ++edge_count[EdgeKey(mesh.faces[f][k], mesh.faces[f][(k + 1) % 3])];
      vertex.emplace(mesh.faces[f][k], 0);
    }
  }
  std::unordered_map<int, std::vector<int>> boundary;
  for (const auto& [key, n] : edge_count) {
    if (n > 2) return false;
    if (n == 1) {
      const int a = static_cast<int>(key >> 32), b = static_cast<int>(key & 0xffffffffu);
      boundary[a].push_back(b);
      boundary[b].push_back(a);
    }
  }
  const int64_t euler = static_cast<int64_t>(vertex.size()) -
                        static_cast<int64_t>(edge_count.size()) + static_cast<int64_t>(faces.size());
  if (euler != 1 || boundary.empty()) return false;
  for (const auto& [v, adj] : boundary) {
    if (adj.size() != 2) return false;
  }
  // Boundary components.
  std::unordered_map<int, char> seen;
  int loops = 0;
  for (const auto& [start, adj] : boundary) {
    if (seen[start]) continue;
    ++loops;
    std::vector<int> stack{start};
    seen[start] = 1;
    while (!stack.empty()) {
      const int v = stack.back();
      stack.pop_back();
      for (int w : boundary[v]) {
        if (!seen[w]) seen[w] = 1, stack.push_back(w);
      }
    }
  }
  return loops == 1;
}

Eigen::Vector3d Centroid(const TriangleMesh& mesh, int f) {
  return ((mesh.vertices[mesh.faces[f][0]] + mesh.vertices[mesh.faces[f][1]] +
           mesh.vertices[mesh.faces[f][2]]) / 3.0f).cast<double>();
}

// Cuts `faces` through the median along the longest principal axis of the face centroids
// into connected parts.
void Bisect(const TriangleMesh& mesh, const std::vector<std::vector<int>>& neighbours,
            const std::vector<int>& faces, std::vector<std::vector<int>>* parts) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int f : faces) mean += Centroid(mesh, f);
  mean /= static_cast<double>(faces.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (int f : faces) {
    const Eigen::Vector3d d = Centroid(mesh, f) - mean;
    cov += d * d.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  const Eigen::Vector3d axis = eig.eigenvectors().col(2);
  std::vector<double> proj;
  for (int f : faces) proj.push_back(axis.dot(Centroid(mesh, f)));
  std::vector<double> sorted = proj;
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  const double median = sorted[sorted.size() / 2];
  std::vector<int> label(mesh.faces.size(), 0);
  for (size_t i = 0; i < faces.size(); ++i) label[faces[i]] = proj[i] < median ? 0 : 1;
  *parts = Components(faces, neighbours, label);
}

void SplitUntilDisc(const TriangleMesh& mesh, const std::vector<std::vector<int>>& neighbours,
                    std::vector<int> faces, int depth, std::vector<std::vector<int>>* out) {
  if (faces.size() <= 1 || depth >= 16 || IsDisc(mesh, faces)) {
    out->push_back(std::move(faces));
    return;
  }
  std::vector<std::vector<int>> parts;
  Bisect(mesh, neighbours, faces, &parts);
  if (parts.size() == 1) {  // cannot split further
    out->push_back(std::move(faces));
    return;
  }
  for (auto& part : parts) SplitUntilDisc(mesh, neighbours, std::move(part), depth + 1, out);
}

double SignedArea(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c) {
  return 0.5 * ((b - a).x() * (c - a).y() - (b - a).y() * (c - a).x());
}

struct FlatChart {
  std::vector<int> vertices;            // mesh vertex of each local vertex
  std::vector<Eigen::Vector3i> faces;   // local indices
  std::vector<Eigen::Vector2d> uv;      // metres after scaling
  bool conformal = false;
  int64_t flipped = 0;
  double stretch_spread = 1;  // 90th / 10th percentile of the faces' area scale
  Eigen::Vector2d min, max;
};

int64_t CountFlips(const FlatChart& c) {
  int64_t n = 0;
  for (const auto& f : c.faces) n += SignedArea(c.uv[f[0]], c.uv[f[1]], c.uv[f[2]]) < 0;
  return n;
}

// Orthographic projection onto the plane of the chart's two main axes.
std::vector<Eigen::Vector2d> PlanarUv(const TriangleMesh& mesh, const FlatChart& c) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int v : c.vertices) mean += mesh.vertices[v].cast<double>();
  mean /= static_cast<double>(c.vertices.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (int v : c.vertices) {
    const Eigen::Vector3d d = mesh.vertices[v].cast<double>() - mean;
    cov += d * d.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  std::vector<Eigen::Vector2d> uv;
  for (int v : c.vertices) {
    const Eigen::Vector3d d = mesh.vertices[v].cast<double>() - mean;
    uv.emplace_back(d.dot(eig.eigenvectors().col(2)), d.dot(eig.eigenvectors().col(1)));
  }
  return uv;
}

bool ConformalUv(const TriangleMesh& mesh, const FlatChart& c, std::vector<Eigen::Vector2d>* uv) {
  if (c.faces.size() < 2) return false;
  SurfaceMesh sm;
  std::vector<SurfaceMesh::Vertex_index> vi;
  for (int v : c.vertices) {
    const auto& p = mesh.vertices[v];
    vi.push_back(sm.add_vertex(Kernel::Point_3(p.x(), p.y(), p.z())));
  }
  for (const auto& f : c.faces) {
    if (sm.add_face(vi[f[0]], vi[f[1]], vi[f[2]]) == SurfaceMesh::null_face()) return false;
  }
  const auto border = CGAL::Polygon_mesh_processing::longest_border(sm).first;
  if (border == SurfaceMesh::null_halfedge()) return false;
  auto uv_map = sm.add_property_map<SurfaceMesh::Vertex_index, Kernel::Point_2>("v:uv").first;
  const SMP::Error_code err =
      SMP::parameterize(sm, SMP::LSCM_parameterizer_3<SurfaceMesh>(), border, uv_map);
  if (err != SMP::OK) return false;
  uv->clear();
  for (auto v : vi) {
    const auto& q = uv_map[v];
    if (!std::isfinite(q.x()) || !std::isfinite(q.y())) return false;
    uv->emplace_back(q.x(), q.y());
  }
  return true;
}

FlatChart Flatten(const TriangleMesh& mesh, const std::vector<int>& faces) {
  FlatChart c;
  std::unordered_map<int, int> local;
  for (int f : faces) {
    Eigen::Vector3i lf;
    for (int k = 0; k < 3; ++k) {
      const auto [it, inserted] = local.emplace(mesh.faces[f][k], static_cast<int>(c.vertices.size()));
      if (inserted) c.vertices.push_back(mesh.faces[f][k]);
      lf[k] = it->second;
    }
    c.faces.push_back(lf);
  }
  c.conformal = ConformalUv(mesh, c, &c.uv);
  if (!c.conformal) c.uv = PlanarUv(mesh, c);
  double signed_sum = 0;
  for (const auto& f : c.faces) signed_sum += SignedArea(c.uv[f[0]], c.uv[f[1]], c.uv[f[2]]);
  if (signed_sum < 0) {
    for (auto& q : c.uv) q.x() = -q.x();
  }
  c.flipped = CountFlips(c);
  if (c.flipped > 0 && c.conformal) {
    FlatChart planar = c;
    planar.uv = PlanarUv(mesh, c);
    double s = 0;
    for (const auto& f : planar.faces) s += SignedArea(planar.uv[f[0]], planar.uv[f[1]], planar.uv[f[2]]);
    if (s < 0) {
      for (auto& q : planar.uv) q.x() = -q.x();
    }
    planar.flipped = CountFlips(planar);
    if (planar.flipped < c.flipped) {
      planar.conformal = false;
      c = std::move(planar);
    }
  }
  // Metric scale: the flattened area equals the surface area.
  std::vector<double> face_area3(faces.size()), face_area2(faces.size());
  double area3 = 0, area2 = 0;
  for (size_t i = 0; i < faces.size(); ++i) {
    const auto& f = mesh.faces[faces[i]];
    face_area3[i] = 0.5 * (mesh.vertices[f[1]] - mesh.vertices[f[0]])
                              .cross(mesh.vertices[f[2]] - mesh.vertices[f[0]])
                              .cast<double>()
                              .norm();
    face_area2[i] = std::abs(SignedArea(c.uv[c.faces[i][0]], c.uv[c.faces[i][1]], c.uv[c.faces[i][2]]));
    area3 += face_area3[i], area2 += face_area2[i];
  }
  const double scale = area2 > 0 && area3 > 0 ? std::sqrt(area3 / area2) : 1.0;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& q : c.uv) mean += q;
  mean /= static_cast<double>(c.uv.size());
  Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
  for (const auto& q : c.uv) cov += (q - mean) * (q - mean).transpose();
  // Longest axis along u: charts pack into shelves more tightly lying flat.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);
  Eigen::Matrix2d r;
  r.row(0) = eig.eigenvectors().col(1).transpose();
  r.row(1) = eig.eigenvectors().col(0).transpose();
  if (r.determinant() < 0) r.row(1) *= -1;
  // Spread of the area scale over the faces: conformal maps of strongly curved charts
  // shrink parts of them, which then get few texels.
  std::vector<double> ratio;
  for (size_t i = 0; i < faces.size(); ++i) {
    if (face_area3[i] > 0) ratio.push_back(scale * scale * face_area2[i] / face_area3[i]);
  }
  if (ratio.size() >= 10) {
    std::sort(ratio.begin(), ratio.end());
    c.stretch_spread = ratio[ratio.size() * 9 / 10] / std::max(1e-12, ratio[ratio.size() / 10]);
  }
  c.min = Eigen::Vector2d::Constant(1e30);
  c.max = Eigen::Vector2d::Constant(-1e30);
  for (auto& q : c.uv) {
    q = scale * (r * (q - mean));
    c.min = c.min.cwiseMin(q);
    c.max = c.max.cwiseMax(q);
  }
  return c;
}

struct Placement {
  int x = 0, y = 0;  // top-left texel of the chart's box
};

// Shelf packing, tallest charts first; returns the height used.
int Pack(const std::vector<Eigen::Vector2i>& boxes, int width, int gutter, std::vector<Placement>* out) {
  std::vector<int> order(boxes.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return boxes[a].y() > boxes[b].y(); });
  out->assign(boxes.size(), Placement());
  int x = gutter, y = gutter, shelf = 0;
  for (int i : order) {
    if (boxes[i].x() + 2 * gutter > width) return std::numeric_limits<int>::max();
    if (x + boxes[i].x() + gutter > width) {
      x = gutter;
      y += shelf + gutter;
      shelf = 0;
    }
    (*out)[i] = {x, y};
    x += boxes[i].x() + gutter;
    shelf = std::max(shelf, boxes[i].y());
  }
  return y + shelf + gutter;
}

}  // namespace

void AtlasOptions::Check() const {
  if (!(texels_per_metre > 0)) ThrowError("texture: the texel density must be positive.");
  if (max_size < 64 || max_size > 16384) ThrowError("texture: --max-size must be in [64, 16384].");
  if (gutter < 1 || gutter > 64) ThrowError("texture: --gutter must be in [1, 64] texels.");
}

std::vector<std::vector<int>> SegmentCharts(const TriangleMesh& mesh,
                                            const std::vector<int>& face_label) {
  FACEMVS_CHECK(face_label.size() == mesh.faces.size());
  const auto neighbours = FaceNeighbours(mesh);
  std::vector<int> label = face_label;
  // A face takes the label most of its neighbours agree on (ragged chart borders and
  // islands of one face cost seams and atlas space).
  for (int pass = 0; pass < 8; ++pass) {
    for (size_t f = 0; f < label.size(); ++f) {
      const auto& n = neighbours[f];
      for (size_t i = 0; i < n.size(); ++i) {
        int votes = 0;
        for (size_t j = 0; j < n.size(); ++j) votes += label[n[j]] == label[n[i]];
        if (votes >= 2 && label[n[i]] != label[f]) {
          label[f] = label[n[i]];
          break;
        }
      }
    }
  }
  std::vector<int> all(mesh.faces.size());
  std::iota(all.begin(), all.end(), 0);
  auto comps = Components(all, neighbours, label);
  // Small pieces join the neighbouring piece they share most edges with.
  const size_t min_faces = 100;
  std::vector<int> comp_of(mesh.faces.size());
  for (size_t c = 0; c < comps.size(); ++c) {
    for (int f : comps[c]) comp_of[f] = static_cast<int>(c);
  }
  bool merged = false;
  for (size_t c = 0; c < comps.size(); ++c) {
    if (comps[c].size() >= min_faces) continue;
    std::unordered_map<int, int> shared;
    for (int f : comps[c]) {
      for (int g : neighbours[f]) {
        if (comp_of[g] != static_cast<int>(c)) ++shared[comp_of[g]];
      }
    }
    int best = -1, best_n = 0;
    for (const auto& [other, n] : shared) {
      if (n > best_n || (n == best_n && other < best)) best = other, best_n = n;
    }
    if (best < 0) continue;
    for (int f : comps[c]) label[f] = label[comps[best].front()];
    merged = true;
  }
  if (merged) comps = Components(all, neighbours, label);
  std::vector<std::vector<int>> charts;
  for (auto& c : comps) SplitUntilDisc(mesh, neighbours, std::move(c), 0, &charts);
  return charts;
}

UvAtlas BuildAtlas(const TriangleMesh& mesh, const std::vector<std::vector<int>>& input_charts,
                   const AtlasOptions& o) {
  o.Check();
  // Flatten each chart; one whose texel density would vary more than 2:1 (10th to 90th
  // percentile) is halved and flattened again.
  const auto neighbours = FaceNeighbours(mesh);
  std::vector<std::vector<FlatChart>> pieces(input_charts.size());
  std::vector<std::vector<std::vector<int>>> piece_faces(input_charts.size());
#pragma omp parallel for schedule(dynamic, 1)
  for (int64_t i = 0; i < static_cast<int64_t>(input_charts.size()); ++i) {
    std::vector<std::pair<std::vector<int>, int>> todo{{input_charts[i], 0}};
    while (!todo.empty()) {
      auto [faces, depth] = std::move(todo.back());
      todo.pop_back();
      FlatChart c = Flatten(mesh, faces);
      if (c.stretch_spread > 2.0 && faces.size() >= 200 && depth < 8) {
        std::vector<std::vector<int>> halves;
        Bisect(mesh, neighbours, faces, &halves);
        if (halves.size() > 1) {
          for (auto& h : halves) todo.emplace_back(std::move(h), depth + 1);
          continue;
        }
      }
      pieces[i].push_back(std::move(c));
      piece_faces[i].push_back(std::move(faces));
    }
  }
  std::vector<FlatChart> flat;
  std::vector<std::vector<int>> charts;
  for (size_t i = 0; i < pieces.size(); ++i) {
    for (size_t k = 0; k < pieces[i].size(); ++k) {
      flat.push_back(std::move(pieces[i][k]));
      charts.push_back(std::move(piece_faces[i][k]));
    }
  }

  UvAtlas atlas;
  atlas.charts = static_cast<int>(charts.size());
  double density = o.texels_per_metre;
  std::vector<Placement> placement;
  std::vector<Eigen::Vector2i> boxes(flat.size());
  for (;;) {
    double area = 0;
    for (size_t i = 0; i < flat.size(); ++i) {
      const Eigen::Vector2d extent = (flat[i].max - flat[i].min) * density;
      boxes[i] = Eigen::Vector2i(static_cast<int>(std::ceil(extent.x())) + 1,
                                 static_cast<int>(std::ceil(extent.y())) + 1);
      area += double(boxes[i].x() + o.gutter) * (boxes[i].y() + o.gutter);
    }
    // Square atlases in steps of 64 texels (powers of two waste up to three quarters).
    int size = std::max(64, static_cast<int>(std::ceil(std::sqrt(area) / 64)) * 64);
    for (; size <= o.max_size; size += 64) {
      if (Pack(boxes, size, o.gutter, &placement) <= size) break;
    }
    if (size <= o.max_size) {
      atlas.size = size;
      break;
    }
    density *= 0.85;
  }
  if (density < o.texels_per_metre) {
    LogInfo("texture: density lowered to ", density, " texels/m to fit ", o.max_size, "^2 texels");
  }
  atlas.texels_per_metre = density;
  atlas.face_texcoords.resize(mesh.faces.size());
  atlas.face_chart.assign(mesh.faces.size(), -1);
  const double s = atlas.size;
  double uv_area = 0;
  for (size_t i = 0; i < flat.size(); ++i) {
    const auto& c = flat[i];
    atlas.conformal_charts += c.conformal;
    atlas.flipped_faces += c.flipped;
    const int base = static_cast<int>(atlas.texcoords.size());
    for (const auto& q : c.uv) {
      const double x = placement[i].x + 0.5 + (q.x() - c.min.x()) * density;
      const double y = placement[i].y + 0.5 + (q.y() - c.min.y()) * density;
      atlas.texcoords.emplace_back(static_cast<float>(x / s), static_cast<float>(1.0 - y / s));
    }
    for (size_t k = 0; k < c.faces.size(); ++k) {
      atlas.face_texcoords[charts[i][k]] = c.faces[k] + Eigen::Vector3i::Constant(base);
      atlas.face_chart[charts[i][k]] = static_cast<int>(i);
      uv_area += std::abs(SignedArea(c.uv[c.faces[k][0]], c.uv[c.faces[k][1]], c.uv[c.faces[k][2]]));
    }
  }
  atlas.coverage = uv_area * density * density / (s * s);
  return atlas;
}

}  // namespace facemvs
