#include "facemvs/morph/morphable_model.h"

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {
namespace {

// RAII over the HDF5 C API (the C++ bindings are an optional Debian package).
class H5File {
 public:
  explicit H5File(const std::string& path) : path_(path) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors are reported by us
    if (!FileExists(path)) {
      ThrowError("Morphable model '", path, "' does not exist; pass --model with an HDF5 file ",
                 "in the Basel Face Model 2017 layout, or leave it out for the shipped model.");
    }
    if (H5Fis_hdf5(path.c_str()) <= 0) {
      ThrowError("Morphable model '", path, "' is not an HDF5 file; it is corrupt or of another ",
                 "format.");
    }
    id_ = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    if (id_ < 0) ThrowError("Cannot open morphable model '", path, "' (corrupt HDF5 file).");
  }
  ~H5File() {
    if (id_ >= 0) H5Fclose(id_);
  }
  bool Has(const std::string& name) const {
    // Walk the path: H5Lexists fails on a missing intermediate group.
    size_t pos = 0;
    while ((pos = name.find('/', pos + 1)) != std::string::npos) {
      if (H5Lexists(id_, name.substr(0, pos).c_str(), H5P_DEFAULT) <= 0) return false;
    }
    return H5Lexists(id_, name.c_str(), H5P_DEFAULT) > 0;
  }
  // Reads a numeric dataset converted to T; dims receives its shape.
  template <typename T>
  std::vector<T> Read(const std::string& name, std::vector<hsize_t>* dims) const {
    if (!Has(name)) {
      ThrowError("Morphable model '", path_, "' has no dataset '", name,
                 "'; it is not in the Basel Face Model 2017 layout.");
    }
    const hid_t d = H5Dopen2(id_, name.c_str(), H5P_DEFAULT);
    const hid_t space = H5Dget_space(d);
    const int rank = H5Sget_simple_extent_ndims(space);
    dims->assign(std::max(rank, 0), 0);
    if (rank > 0) H5Sget_simple_extent_dims(space, dims->data(), nullptr);
    hsize_t total = 1;
    for (hsize_t v : *dims) total *= v;
    std::vector<T> data(total);
    const hid_t type = std::is_same_v<T, float> ? H5T_NATIVE_FLOAT : H5T_NATIVE_INT;
    const herr_t status =
        total ? H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()) : 0;
    H5Sclose(space);
    H5Dclose(d);
    if (status < 0) {
      ThrowError("Morphable model '", path_, "': dataset '", name,
                 "' cannot be read as numbers; the file is corrupt.");
    }
    return data;
  }
  std::vector<std::string> ReadStrings(const std::string& name) const {
    std::vector<std::string> out;
    if (!Has(name)) return out;
    const hid_t d = H5Dopen2(id_, name.c_str(), H5P_DEFAULT);
    const hid_t space = H5Dget_space(d);
    hsize_t n = 0;
    H5Sget_simple_extent_dims(space, &n, nullptr);
    // Read with the file's own string type (its character set may be UTF-8).
    const hid_t file_type = H5Dget_type(d);
    const hid_t type = H5Tget_native_type(file_type, H5T_DIR_ASCEND);
    H5Tclose(file_type);
    if (H5Tis_variable_str(type) > 0) {
      std::vector<char*> raw(n, nullptr);
      if (H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, raw.data()) >= 0) {
        for (char* s : raw) out.emplace_back(s ? s : "");
        H5Dvlen_reclaim(type, space, H5P_DEFAULT, raw.data());
      }
    } else {
      const size_t size = H5Tget_size(type);
      std::vector<char> raw(n * size + 1, 0);
      if (H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, raw.data()) >= 0) {
        for (hsize_t i = 0; i < n; ++i) {
          out.emplace_back(raw.data() + i * size, strnlen(raw.data() + i * size, size));
        }
      }
    }
    H5Tclose(type);
    H5Sclose(space);
    H5Dclose(d);
    return out;
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  hid_t id_ = -1;
};

[[noreturn]] void Malformed(const H5File& f, const std::string& name, const std::string& what) {
  ThrowError("Morphable model '", f.path(), "': dataset '", name, "' ", what, ".");
}

// Reads `prefix`/{mean,pcaBasis,pcaVariance} with n3 rows, keeping at most `max_modes`.
void ReadPcaModel(const H5File& f, const std::string& prefix, int max_modes, int64_t n3,
                  Eigen::VectorXf* mean, Eigen::MatrixXf* basis, Eigen::VectorXf* variance) {
  std::vector<hsize_t> dims;
  const auto m = f.Read<float>(prefix + "/mean", &dims);
  if (static_cast<int64_t>(m.size()) != n3) {
    Malformed(f, prefix + "/mean", StrCat("has ", m.size(), " values, expected ", n3));
  }
  const auto b = f.Read<float>(prefix + "/pcaBasis", &dims);
  if (dims.size() != 2 || static_cast<int64_t>(dims[0]) != n3) {
    Malformed(f, prefix + "/pcaBasis", StrCat("must be 3N x K with 3N = ", n3));
  }
  const int k_all = static_cast<int>(dims[1]);
  const auto v = f.Read<float>(prefix + "/pcaVariance", &dims);
  if (static_cast<int>(v.size()) != k_all) {
    Malformed(f, prefix + "/pcaVariance", StrCat("has ", v.size(), " values for ", k_all,
                                                 " modes"));
  }
  const int k = max_modes < 0 ? k_all : std::min(max_modes, k_all);
  *mean = Eigen::Map<const Eigen::VectorXf>(m.data(), n3);
  // Stored row-major (3N rows of K values).
  const Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>
      full(b.data(), n3, k_all);
  *basis = full.leftCols(k);
  *variance = Eigen::Map<const Eigen::VectorXf>(v.data(), k_all).head(k);
  for (int i = 0; i < k; ++i) {
    if (!((*variance)[i] >= 0)) Malformed(f, prefix + "/pcaVariance", "holds a negative value");
  }
}

}  // namespace

void MorphableModelOptions::Check() const {
  if (max_identity_modes < -1 || max_expression_modes < -1) {
    ThrowError("Mode counts must be -1 (all) or non-negative.");
  }
}

MorphableModel LoadMorphableModel(const std::string& path, const MorphableModelOptions& options) {
  options.Check();
  const H5File f(path);
  MorphableModel model;
  std::vector<hsize_t> dims;
  const auto mean_probe = f.Read<float>("shape/model/mean", &dims);
  const int64_t n3 = static_cast<int64_t>(mean_probe.size());
  if (n3 == 0 || n3 % 3 != 0) Malformed(f, "shape/model/mean", "must hold 3N values");
  ReadPcaModel(f, "shape/model", options.max_identity_modes, n3, &model.shape_mean,
               &model.shape_basis, &model.shape_variance);
  ReadPcaModel(f, "expression/model", options.max_expression_modes, n3, &model.expression_mean,
               &model.expression_basis, &model.expression_variance);
  const int nv = static_cast<int>(n3 / 3);

  const auto cells = f.Read<int>("shape/representer/cells", &dims);
  if (dims.size() != 2 || dims[0] != 3) Malformed(f, "shape/representer/cells", "must be 3 x M");
  const size_t m = dims[1];
  for (size_t t = 0; t < m; ++t) {
    Eigen::Vector3i face(cells[t], cells[m + t], cells[2 * m + t]);
    for (int c = 0; c < 3; ++c) {
      if (face[c] < 0 || face[c] >= nv) {
        Malformed(f, "shape/representer/cells", StrCat("refers to vertex ", face[c], " of ", nv));
      }
    }
    model.faces.push_back(face);
  }

  if (f.Has("expression/blendshapes/deltas")) {
    const auto deltas = f.Read<float>("expression/blendshapes/deltas", &dims);
    if (dims.size() != 2 || static_cast<int64_t>(dims[1]) != n3) {
      Malformed(f, "expression/blendshapes/deltas", "must be B x 3N");
    }
    model.blendshape_deltas =
        Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
            deltas.data(), dims[0], n3);
    model.blendshape_names = f.ReadStrings("expression/blendshapes/names");
    if (model.blendshape_names.size() != dims[0]) {
      Malformed(f, "expression/blendshapes/names", "does not name every blendshape");
    }
  }
  if (f.Has("landmarks/ibug68")) {
    model.landmarks_ibug68 = f.Read<int>("landmarks/ibug68", &dims);
    if (model.landmarks_ibug68.size() != 68) Malformed(f, "landmarks/ibug68", "must hold 68 ids");
    for (int id : model.landmarks_ibug68) {
      if (id < 0 || id >= nv) Malformed(f, "landmarks/ibug68", StrCat("holds vertex id ", id));
    }
  }
  for (const char* region : kModelRegionNames) {
    const std::string name = std::string("regions/") + region;
    if (!f.Has(name)) continue;
    const auto range = f.Read<int>(name, &dims);
    if (range.size() != 2 || range[0] < 0 || range[1] > nv || range[0] >= range[1]) {
      Malformed(f, name, "must be a vertex id range [first, last)");
    }
    model.regions[region] = {range[0], range[1]};
  }
  return model;
}

Eigen::VectorXf MorphableModel::Shape(const Eigen::VectorXf& alpha,
                                      const Eigen::VectorXf& beta) const {
  if (alpha.size() > NumIdentityModes() || beta.size() > NumExpressionModes()) {
    ThrowError("Too many coefficients: the model has ", NumIdentityModes(), " identity and ",
               NumExpressionModes(), " expression modes.");
  }
  Eigen::VectorXf s = shape_mean;
  if (alpha.size()) {
    s += shape_basis.leftCols(alpha.size()) *
         (shape_variance.head(alpha.size()).cwiseSqrt().cwiseProduct(alpha));
  }
  if (beta.size()) {
    s += expression_mean + expression_basis.leftCols(beta.size()) *
                               (expression_variance.head(beta.size()).cwiseSqrt().cwiseProduct(beta));
  }
  return s;
}

void MorphableModel::AddBlendshape(const std::string& name, float w, Eigen::VectorXf* shape) const {
  for (size_t i = 0; i < blendshape_names.size(); ++i) {
    if (blendshape_names[i] == name) {
      *shape += w * blendshape_deltas.row(i).transpose();
      return;
    }
  }
  std::string known;
  for (size_t i = 0; i < blendshape_names.size() && i < 6; ++i) known += blendshape_names[i] + " ";
  ThrowError("Unknown expression '", name, "'; the model's blendshapes include: ", known, "...");
}

TriangleMesh MorphableModel::ToMesh(const Eigen::VectorXf& shape) const {
  FACEMVS_CHECK(shape.size() == shape_mean.size());
  TriangleMesh mesh;
  mesh.vertices.resize(NumVertices());
  for (int v = 0; v < NumVertices(); ++v) mesh.vertices[v] = shape.segment<3>(3 * v);
  mesh.faces = faces;
  mesh.ComputeVertexNormals();
  return mesh;
}

bool MorphableModel::InRegion(const std::string& name, int v) const {
  auto it = regions.find(name);
  return it != regions.end() && v >= it->second.first && v < it->second.second;
}

std::vector<uint8_t> ForeheadVertices(const MorphableModel& m, const Eigen::VectorXf& shape,
                                      double height_fraction) {
  const int n = m.NumVertices();
  std::vector<uint8_t> out(n, 0);
  if (m.landmarks_ibug68.size() != 68 || shape.size() != 3 * n || height_fraction <= 0) return out;
  const auto at = [&](int l) -> Eigen::Vector3f {
    return shape.segment<3>(3 * m.landmarks_ibug68[l]);
  };
  const Eigen::Vector3f chin = at(8), nasion = at(27), nose_tip = at(30);
  Eigen::Vector3f brows = Eigen::Vector3f::Zero();
  for (int l = 17; l < 27; ++l) brows += at(l) / 10;
  const float height = (nasion - chin).norm();
  const Eigen::Vector3f up = (nasion - chin).normalized();
  Eigen::Vector3f right = at(26) - at(17);
  right = (right - right.dot(up) * up).normalized();
  Eigen::Vector3f forward = right.cross(up);
  if (forward.dot(nose_tip - nasion) < 0) forward = -forward;
  const float half_width = 0.5f * (at(26) - at(17)).dot(right);
  // The brows' outer ends sit on the temples, a face depth behind the nose: the forehead is
  // the part of the head in front of the plane through them.
  const float back = std::min(at(17).dot(forward), at(26).dot(forward));
  const bool has_face = m.regions.count("face") > 0;
  for (int v = 0; v < n; ++v) {
    if (has_face && !m.InRegion("face", v)) continue;
    const Eigen::Vector3f p = shape.segment<3>(3 * v);
    const float h = (p - brows).dot(up);
    if (h < 0 || h > height_fraction * height) continue;
    if (std::abs((p - brows).dot(right)) > half_width) continue;
    if (p.dot(forward) < back) continue;
    out[v] = 1;
  }
  return out;
}

std::string ShippedModelPath() {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  std::vector<fs::path> candidates;
  if (!ec) {
    candidates.push_back(exe.parent_path().parent_path() / FACEMVS_INSTALLED_MODEL);
    candidates.push_back(exe.parent_path() / fs::path(FACEMVS_INSTALLED_MODEL).filename());
  }
  candidates.push_back(FACEMVS_SOURCE_MODEL);
  for (const auto& c : candidates) {
    if (fs::is_regular_file(c, ec)) return c.lexically_normal().string();
  }
  return "";
}

std::string ResolveModelPath(const std::string& requested) {
  std::string path = requested;
  const char* env = std::getenv("FACEMVS_MODEL");
  if (path.empty() && env && *env) path = env;
  if (path == "none") return "";
  if (path.empty()) return ShippedModelPath();
  if (!FileExists(path)) {
    ThrowError("The face model '", path, "' does not exist; pass an HDF5 model with --model, ",
               "or --no-model to run without one.");
  }
  return path;
}

}  // namespace facemvs
