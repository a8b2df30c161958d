#include "facemvs/mesh/reconstruct.h"

#include <CGAL/Advancing_front_surface_reconstruction.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Orthogonal_k_neighbor_search.h>
#include <CGAL/Search_traits_3.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/compute_average_spacing.h>
#include <CGAL/grid_simplify_point_set.h>
#include <CGAL/jet_smooth_point_set.h>
#include <CGAL/remove_outliers.h>
#include <CGAL/Polygon_mesh_processing/border.h>
#include <CGAL/Polygon_mesh_processing/triangulate_hole.h>
#include <CGAL/poisson_surface_reconstruction.h>
#include <CGAL/property_map.h>

#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <OpenMesh/Tools/Decimater/DecimaterT.hh>
#include <OpenMesh/Tools/Decimater/ModQuadricT.hh>

#include <algorithm>
#include <chrono>
#include <map>
#include <numeric>
#include <queue>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/mesh_io.h"

namespace facemvs {
namespace {

// Neighbours over which a point's distance from the others is judged.
constexpr int kOutlierNeighbours = 24;

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = Kernel::Point_3;
using Vector = Kernel::Vector_3;
using PointNormal = std::pair<Point, Vector>;
using SurfaceMesh = CGAL::Surface_mesh<Point>;
using SearchTraits = CGAL::Search_traits_3<Kernel>;
using NeighborSearch = CGAL::Orthogonal_k_neighbor_search<SearchTraits>;
using OMesh = OpenMesh::TriMesh_ArrayKernelT<>;

// Nearest input point index through a map from point to index.
class NearestPoint {
 public:
  explicit NearestPoint(const std::vector<PointNormal>& points) {
    for (size_t i = 0; i < points.size(); ++i) index_[points[i].first] = static_cast<int>(i);
    for (const auto& p : points) tree_.insert(p.first);
  }
  int Find(const Point& q, double* distance) const {
    NeighborSearch search(tree_, q, 1);
    const auto it = search.begin();
    *distance = std::sqrt(it->second);
    const auto found = index_.find(it->first);
    return found == index_.end() ? -1 : found->second;
  }

 private:
  NeighborSearch::Tree tree_;
  std::map<Point, int> index_;
};

TriangleMesh FromSurfaceMesh(const SurfaceMesh& sm) {
  TriangleMesh out;
  std::map<SurfaceMesh::Vertex_index, int> index;
  for (auto v : sm.vertices()) {
    index[v] = static_cast<int>(out.vertices.size());
    const Point& p = sm.point(v);
    out.vertices.emplace_back(p.x(), p.y(), p.z());
  }
  for (auto f : sm.faces()) {
    std::vector<int> ids;
    for (auto v : CGAL::vertices_around_face(sm.halfedge(f), sm)) ids.push_back(index[v]);
    if (ids.size() == 3) out.faces.emplace_back(ids[0], ids[1], ids[2]);
  }
  return out;
}

OMesh ToOpenMesh(const TriangleMesh& mesh, int64_t* rejected) {
  OMesh om;
  std::vector<OMesh::VertexHandle> handles;
  for (const auto& v : mesh.vertices) handles.push_back(om.add_vertex(OMesh::Point(v.x(), v.y(), v.z())));
  for (const auto& f : mesh.faces) {
    const auto fh = om.add_face(handles[f[0]], handles[f[1]], handles[f[2]]);
    if (!fh.is_valid()) ++*rejected;  // would make the mesh non-manifold
  }
  return om;
}

TriangleMesh FromOpenMesh(const OMesh& om) {
  TriangleMesh out;
  for (auto v : om.vertices()) {
    const auto& p = om.point(v);
    out.vertices.emplace_back(p[0], p[1], p[2]);
  }
  for (auto f : om.faces()) {
    std::vector<int> ids;
    for (auto v : om.fv_range(f)) ids.push_back(v.idx());
    out.faces.emplace_back(ids[0], ids[1], ids[2]);
  }
  return out;
}

// Gives each fan of faces around a vertex its own copy of the vertex (two surfaces touching at
// one point, which removing faces can leave): the surface stays and every vertex is manifold.
int64_t SplitNonManifoldVertices(TriangleMesh* mesh) {
  std::vector<std::vector<int>> faces_of(mesh->vertices.size());
  for (size_t f = 0; f < mesh->faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) faces_of[mesh->faces[f][k]].push_back(static_cast<int>(f));
  }
  int64_t added = 0;
  for (size_t v = 0; v < faces_of.size(); ++v) {
    const std::vector<int>& around = faces_of[v];
    if (around.size() < 2) continue;
    // Faces around v are in one fan when linked by edges from v.
    std::vector<int> fan(around.size());
    std::iota(fan.begin(), fan.end(), 0);
    const auto root = [&](int i) {
      while (fan[i] != i) i = fan[i];
      return i;
    };
    for (size_t i = 0; i < around.size(); ++i) {
      for (size_t j = i + 1; j < around.size(); ++j) {
        int shared = 0;
        for (int a = 0; a < 3; ++a) {
          for (int b = 0; b < 3; ++b) {
            const int x = mesh->faces[around[i]][a];
            shared += x != static_cast<int>(v) && x == mesh->faces[around[j]][b];
          }
        }
        if (shared > 0) fan[root(static_cast<int>(i))] = root(static_cast<int>(j));
      }
    }
    std::map<int, int> copy_of_fan;  // fan root -> vertex index
    for (size_t i = 0; i < around.size(); ++i) {
      const int r = root(static_cast<int>(i));
      if (copy_of_fan.empty()) copy_of_fan[r] = static_cast<int>(v);
      auto it = copy_of_fan.find(r);
      if (it == copy_of_fan.end()) {
        it = copy_of_fan.emplace(r, static_cast<int>(mesh->vertices.size())).first;
        mesh->vertices.push_back(mesh->vertices[v]);
        ++added;
      }
      Eigen::Vector3i& face = mesh->faces[around[i]];
      for (int k = 0; k < 3; ++k) {
        if (face[k] == static_cast<int>(v)) face[k] = it->second;
      }
    }
  }
  return added;
}

int64_t RemoveSmallComponents(OMesh* om, double min_fraction) {
  om->request_face_status();
  om->request_edge_status();
  om->request_vertex_status();
  std::vector<int> component(om->n_faces(), -1);
  std::vector<int64_t> sizes;
  for (auto f : om->faces()) {
    if (component[f.idx()] >= 0) continue;
    const int c = static_cast<int>(sizes.size());
    int64_t size = 0;
    std::queue<OMesh::FaceHandle> queue;
    queue.push(f);
    component[f.idx()] = c;
    while (!queue.empty()) {
      const auto g = queue.front();
      queue.pop();
      ++size;
      for (auto h : om->ff_range(g)) {
        if (component[h.idx()] < 0) component[h.idx()] = c, queue.push(h);
      }
    }
    sizes.push_back(size);
  }
  const int64_t total = static_cast<int64_t>(om->n_faces());
  int64_t removed = 0;
  for (auto f : om->faces()) {
    if (sizes[component[f.idx()]] < min_fraction * total) om->delete_face(f, true);
  }
  for (int64_t s : sizes) removed += s < min_fraction * total ? 1 : 0;
  om->garbage_collection();
  return removed;
}

std::vector<std::vector<OMesh::HalfedgeHandle>> OpenMeshBoundaryLoops(const OMesh& om) {
  std::vector<bool> seen(om.n_halfedges(), false);
  std::vector<std::vector<OMesh::HalfedgeHandle>> loops;
  for (auto h : om.halfedges()) {
    if (!om.is_boundary(h) || seen[h.idx()]) continue;
    std::vector<OMesh::HalfedgeHandle> loop;
    auto g = h;
    do {
      seen[g.idx()] = true;
      loop.push_back(g);
      g = om.next_halfedge_handle(g);
    } while (g != h && loop.size() < om.n_halfedges());
    loops.push_back(loop);
  }
  return loops;
}

// Rotates each face to start at its smallest index (orientation kept), then sorts the faces.
void CanonicalizeFaceOrder(TriangleMesh* mesh) {
  for (auto& f : mesh->faces) {
    while (f[0] > f[1] || f[0] > f[2]) f = Eigen::Vector3i(f[1], f[2], f[0]);
  }
  std::sort(mesh->faces.begin(), mesh->faces.end(),
            [](const Eigen::Vector3i& a, const Eigen::Vector3i& b) {
              return std::lexicographical_compare(a.data(), a.data() + 3, b.data(), b.data() + 3);
            });
}

SurfaceMesh ToSurfaceMesh(const TriangleMesh& mesh) {
  SurfaceMesh sm;
  std::vector<SurfaceMesh::Vertex_index> v;
  for (const auto& p : mesh.vertices) v.push_back(sm.add_vertex(Point(p.x(), p.y(), p.z())));
  for (const auto& f : mesh.faces) sm.add_face(v[f[0]], v[f[1]], v[f[2]]);
  return sm;
}

// Fills every boundary loop of at most max_edges edges, except the mesh's outer border (the
// longest), with a triangulation refined to the surrounding density and faired to the
// surrounding curvature (Liepa, "Filling holes in meshes", SGP 2003).
int64_t FillHoles(TriangleMesh* mesh, int max_edges) {
  SurfaceMesh sm = ToSurfaceMesh(*mesh);
  std::vector<SurfaceMesh::Halfedge_index> cycles;
  CGAL::Polygon_mesh_processing::extract_boundary_cycles(sm, std::back_inserter(cycles));
  std::vector<std::pair<int, SurfaceMesh::Halfedge_index>> sized;
  for (auto h : cycles) {
    int n = 0;
    for (auto g : CGAL::halfedges_around_face(h, sm)) (void)g, ++n;
    sized.emplace_back(n, h);
  }
  std::sort(sized.begin(), sized.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  int64_t filled = 0;
  for (size_t i = 1; i < sized.size(); ++i) {
    if (sized[i].first > max_edges) continue;
    std::vector<SurfaceMesh::Face_index> faces;
    std::vector<SurfaceMesh::Vertex_index> vertices;
    const auto result = CGAL::Polygon_mesh_processing::triangulate_refine_and_fair_hole(
        sm, sized[i].second, std::back_inserter(faces), std::back_inserter(vertices));
    if (!faces.empty()) ++filled;
    (void)result;
  }
  sm.collect_garbage();
  *mesh = FromSurfaceMesh(sm);
  return filled;
}

// Taubin's lambda|mu smoothing with uniform weights; border vertices stay.
void TaubinSmooth(OMesh* om, int iterations) {
  const float lambda = 0.5f, mu = -0.53f;
  std::vector<OMesh::Point> delta(om->n_vertices());
  for (int it = 0; it < 2 * iterations; ++it) {
    const float step = it % 2 == 0 ? lambda : mu;
    for (auto v : om->vertices()) {
      OMesh::Point sum(0, 0, 0);
      int n = 0;
      for (auto w : om->vv_range(v)) sum += om->point(w), ++n;
      delta[v.idx()] = n > 0 && !om->is_boundary(v) ? sum / static_cast<float>(n) - om->point(v)
                                                     : OMesh::Point(0, 0, 0);
    }
    for (auto v : om->vertices()) om->point(v) += step * delta[v.idx()];
  }
}

}  // namespace

void MeshOptions::Check() const {
  if (method != "poisson" && method != "advancing_front") {
    ThrowError("--method must be poisson or advancing_front, not '", method, "'.");
  }
  if (!(grid_spacings > 0) || max_points < 100 || !(trim_spacings > 0) ||
      !(max_edge_spacings > 0) || min_component_fraction < 0 || max_hole_edges < 0 ||
      taubin_iterations < 0 || target_faces < 0 || outlier_spacings < 0) {
    ThrowError("Mesh options must not be negative.");
  }
}

void MeshStageOptions::Check() const {
  if (workspace.empty()) ThrowError("mesh needs --workspace.");
  mesh.Check();
}

std::vector<std::vector<int>> BoundaryLoops(const TriangleMesh& mesh) {
  int64_t rejected = 0;
  const OMesh om = ToOpenMesh(mesh, &rejected);
  std::vector<std::vector<int>> out;
  for (const auto& loop : OpenMeshBoundaryLoops(om)) {
    std::vector<int> ids;
    for (auto h : loop) ids.push_back(om.from_vertex_handle(h).idx());
    out.push_back(ids);
  }
  return out;
}

// The median distance from a point to its nearest neighbour, over up to 20,000 points spread
// evenly through the cloud.
double MedianNeighbourDistance(const std::vector<PointNormal>& points) {
  std::vector<Point> xyz;
  for (const auto& p : points) xyz.push_back(p.first);
  const NeighborSearch::Tree tree(xyz.begin(), xyz.end());
  const size_t step = std::max<size_t>(1, xyz.size() / 20000);
  std::vector<double> distances;
  for (size_t i = 0; i < xyz.size(); i += step) {
    NeighborSearch search(tree, xyz[i], 2);
    for (auto it = search.begin(); it != search.end(); ++it) {
      if (it->second > 0) distances.push_back(std::sqrt(it->second));
    }
  }
  if (distances.empty()) return 0;
  std::nth_element(distances.begin(), distances.begin() + distances.size() / 2, distances.end());
  return distances[distances.size() / 2];
}

TriangleMesh ReconstructSurface(const TriangleMesh& cloud, const MeshOptions& o,
                                MeshSummary* summary_out) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  if (cloud.vertices.size() < 100) {
    ThrowError("mesh: the point cloud has ", cloud.vertices.size(),
               " points; at least 100 are needed (run depth and fuse first).");
  }
  if (o.method == "poisson" && !cloud.HasNormals()) {
    ThrowError("mesh: Poisson reconstruction needs oriented normals, and the cloud has none.");
  }
  // CGAL shuffles points (spatial sorting) with its default generator: a fixed seed makes two
  // runs on the same cloud give the same mesh.
  CGAL::get_default_random() = CGAL::Random(0);
  MeshSummary s;
  s.input_points = static_cast<int64_t>(cloud.vertices.size());
  std::vector<PointNormal> points;
  for (size_t i = 0; i < cloud.vertices.size(); ++i) {
    const auto& v = cloud.vertices[i];
    const Eigen::Vector3f n = cloud.HasNormals() ? cloud.normals[i] : Eigen::Vector3f::Zero();
    points.emplace_back(Point(v.x(), v.y(), v.z()), Vector(n.x(), n.y(), n.z()));
  }
  std::vector<int> original;  // input index of each used point, for colours
  {
    std::map<Point, int> index;
    for (size_t i = 0; i < points.size(); ++i) index.emplace(points[i].first, static_cast<int>(i));
    const auto map = CGAL::parameters::point_map(CGAL::First_of_pair_property_map<PointNormal>());
    if (o.grid > 0) {
      s.grid = o.grid;
      points.erase(CGAL::grid_simplify_point_set(points, o.grid, map), points.end());
    } else if (o.grid < 0) {
      s.grid = o.grid_spacings * MedianNeighbourDistance(points);
      std::vector<PointNormal> kept;
      for (int attempt = 0; attempt < 20; ++attempt, s.grid *= 1.25) {
        kept = points;
        kept.erase(CGAL::grid_simplify_point_set(kept, s.grid, map), kept.end());
        if (static_cast<int64_t>(kept.size()) <= o.max_points) break;
      }
      points = std::move(kept);
    }
    for (const auto& p : points) original.push_back(index.at(p.first));
  }
  // Real clouds carry stray points and a depth noise of a few tenths of a pixel's footprint:
  // the farthest few from their neighbours go, and the rest settle onto a local jet surface
  // (Cazals & Pouget, "Estimating differential quantities using polynomial fitting of
  // osculating jets", SGP 2003) before any triangle is made. Indices keep each point's
  // input colour and normal.
  if ((o.outlier_fraction > 0 || o.smooth_neighbours > 0) && points.size() > 100) {
    std::vector<Point> xyz;
    for (const auto& p : points) xyz.push_back(p.first);
    std::vector<std::size_t> order(points.size());
    std::iota(order.begin(), order.end(), 0);
    const auto map = CGAL::make_property_map(xyz);
    if (o.outlier_fraction > 0) {
      const double spacing = CGAL::compute_average_spacing<CGAL::Sequential_tag>(
          order, kOutlierNeighbours, CGAL::parameters::point_map(map));
      order.erase(CGAL::remove_outliers<CGAL::Sequential_tag>(
                      order, kOutlierNeighbours,
                      CGAL::parameters::point_map(map)
                          .threshold_percent(100.0 * o.outlier_fraction)
                          .threshold_distance(o.outlier_spacings * spacing)),
                  order.end());
      s.outliers_removed = static_cast<int64_t>(points.size() - order.size());
    }
    // remove_outliers reorders; the input order keeps the result independent of it.
    std::sort(order.begin(), order.end());
    if (o.smooth_neighbours > 0 && order.size() > static_cast<size_t>(o.smooth_neighbours)) {
      CGAL::jet_smooth_point_set<CGAL::Sequential_tag>(order, o.smooth_neighbours,
                                                       CGAL::parameters::point_map(map));
    }
    std::vector<PointNormal> kept;
    std::vector<int> kept_original;
    for (std::size_t i : order) {
      kept.emplace_back(xyz[i], points[i].second);
      kept_original.push_back(original[i]);
    }
    points = std::move(kept);
    original = std::move(kept_original);
  }
  s.used_points = static_cast<int64_t>(points.size());
  s.spacing = CGAL::compute_average_spacing<CGAL::Sequential_tag>(
      points, 6, CGAL::parameters::point_map(CGAL::First_of_pair_property_map<PointNormal>()));

  TriangleMesh raw;
  if (o.method == "poisson") {
    SurfaceMesh sm;
    const bool ok = CGAL::poisson_surface_reconstruction_delaunay(
        points.begin(), points.end(), CGAL::First_of_pair_property_map<PointNormal>(),
        CGAL::Second_of_pair_property_map<PointNormal>(), sm, s.spacing, 20.0,
        o.poisson_facet_spacings, o.poisson_distance_spacings);
    if (!ok || sm.number_of_faces() == 0) {
      ThrowError("mesh: Poisson reconstruction failed; check that the cloud's normals point "
                 "outwards.");
    }
    raw = FromSurfaceMesh(sm);
  } else {
    std::vector<Point> xyz;
    for (const auto& p : points) xyz.push_back(p.first);
    std::vector<std::array<std::size_t, 3>> facets;
    CGAL::advancing_front_surface_reconstruction(xyz.begin(), xyz.end(), std::back_inserter(facets));
    for (const auto& p : xyz) raw.vertices.emplace_back(p.x(), p.y(), p.z());
    for (const auto& f : facets) {
      raw.faces.emplace_back(static_cast<int>(f[0]), static_cast<int>(f[1]), static_cast<int>(f[2]));
    }
    // The facets come out in an order that follows heap addresses (CGAL compares handles), so
    // the same cloud gave differently ordered meshes, and after clean-up different meshes,
    // depending on the process's earlier allocations. A canonical order removes that.
    CanonicalizeFaceOrder(&raw);
  }
  s.faces_reconstructed = static_cast<int64_t>(raw.faces.size());

  // Trim faces far from the data (the invented parts of a closed Poisson surface) and faces
  // that bridge gaps.
  const NearestPoint nearest(points);
  {
    std::vector<Eigen::Vector3i> kept;
    const double limit = o.trim_spacings * s.spacing;
    const double max_edge2 = std::pow(o.max_edge_spacings * s.spacing, 2);
    for (const auto& f : raw.faces) {
      double worst = 0, d = 0;
      for (int k = 0; k < 3; ++k) {
        const auto& v = raw.vertices[f[k]];
        nearest.Find(Point(v.x(), v.y(), v.z()), &d);
        worst = std::max(worst, d);
      }
      if (worst > limit) {
        ++s.faces_trimmed;
        continue;
      }
      double longest2 = 0;
      for (int k = 0; k < 3; ++k) {
        longest2 = std::max<double>(
            longest2, (raw.vertices[f[k]] - raw.vertices[f[(k + 1) % 3]]).squaredNorm());
      }
      if (longest2 > max_edge2) {
        ++s.long_faces_cut;
        continue;
      }
      kept.push_back(f);
    }
    raw.faces = kept;
  }

  int64_t rejected = 0;
  OMesh om = ToOpenMesh(raw, &rejected);
  if (rejected > 0) LogDebug("mesh: ", rejected, " faces skipped to keep the mesh manifold");
  s.components_removed = RemoveSmallComponents(&om, o.min_component_fraction);
  if (o.max_hole_edges > 0) {
    TriangleMesh cleaned = FromOpenMesh(om);
    s.holes_filled = FillHoles(&cleaned, o.max_hole_edges);
    rejected = 0;
    om = ToOpenMesh(cleaned, &rejected);
  }
  if (o.taubin_iterations > 0) TaubinSmooth(&om, o.taubin_iterations);
  if (o.target_faces > 0 && static_cast<int>(om.n_faces()) > o.target_faces) {
    OpenMesh::Decimater::DecimaterT<OMesh> decimater(om);
    OpenMesh::Decimater::ModQuadricT<OMesh>::Handle quadric;
    decimater.add(quadric);
    decimater.initialize();
    decimater.decimate_to_faces(0, o.target_faces);
    om.garbage_collection();
  }
  if (std::any_of(om.vertices().begin(), om.vertices().end(),
                  [&](OMesh::VertexHandle v) { return !om.is_manifold(v); })) {
    TriangleMesh split = FromOpenMesh(om);
    const int64_t copies = SplitNonManifoldVertices(&split);
    rejected = 0;
    om = ToOpenMesh(split, &rejected);
    LogDebug("mesh: ", copies, " vertex copies for surfaces touching at a point (", rejected,
             " faces skipped)");
  }
  // Remove vertices no face uses (trimmed away).
  om.request_vertex_status();
  for (auto v : om.vertices()) {
    if (om.is_isolated(v)) om.delete_vertex(v, false);
  }
  om.garbage_collection();
  s.manifold = true;
  for (auto v : om.vertices()) s.manifold &= om.is_manifold(v);
  s.boundary_loops = static_cast<int>(OpenMeshBoundaryLoops(om).size());

  TriangleMesh mesh = FromOpenMesh(om);
  mesh.ComputeVertexNormals();
  // Orientation and colour from the nearest input point.
  double agreement = 0;
  if (cloud.HasColors()) mesh.colors.resize(mesh.vertices.size());
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const auto& v = mesh.vertices[i];
    double d = 0;
    const int k = nearest.Find(Point(v.x(), v.y(), v.z()), &d);
    if (k < 0) continue;
    const int j = original[k];
    if (cloud.HasNormals()) agreement += mesh.normals[i].dot(cloud.normals[j]);
    if (cloud.HasColors()) mesh.colors[i] = cloud.colors[j];
  }
  if (agreement < 0) {
    for (auto& f : mesh.faces) std::swap(f[1], f[2]);
    mesh.ComputeVertexNormals();
  }
  s.vertices = static_cast<int64_t>(mesh.vertices.size());
  s.faces = static_cast<int64_t>(mesh.faces.size());
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (summary_out) *summary_out = s;
  return mesh;
}

MeshSummary RunMeshStage(const MeshStageOptions& o) {
  o.Check();
  std::string input = o.input;
  if (input.empty()) {
    const std::string regularized = JoinPath(o.workspace, "fused_regularized.ply");
    input = FileExists(regularized) ? regularized : JoinPath(o.workspace, "fused.ply");
  }
  if (!FileExists(input)) {
    ThrowError("mesh: '", input, "' does not exist; run 'facemvs fuse' first.");
  }
  MeshSummary s;
  const TriangleMesh mesh = ReconstructSurface(ReadPlyFile(input), o.mesh, &s);
  CreateDirs(JoinPath(o.workspace, "mesh"));
  WritePlyFile(mesh, JoinPath(o.workspace, "mesh/mesh.ply"));
  return s;
}

}  // namespace facemvs
