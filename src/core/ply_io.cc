#include <cstring>
#include <fstream>
#include <locale>
#include <sstream>
#include <unordered_map>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/mesh_io.h"

namespace facemvs {
namespace {

enum class PlyType { kInt8, kUInt8, kInt16, kUInt16, kInt32, kUInt32, kFloat32, kFloat64 };

int TypeSize(PlyType t) {
  switch (t) {
    case PlyType::kInt8: case PlyType::kUInt8: return 1;
    case PlyType::kInt16: case PlyType::kUInt16: return 2;
    case PlyType::kInt32: case PlyType::kUInt32: case PlyType::kFloat32: return 4;
    case PlyType::kFloat64: return 8;
  }
  return 0;
}

bool ParseType(const std::string& s, PlyType* t) {
  static const std::unordered_map<std::string, PlyType> kTypes = {
      {"char", PlyType::kInt8},     {"int8", PlyType::kInt8},     {"uchar", PlyType::kUInt8},
      {"uint8", PlyType::kUInt8},   {"short", PlyType::kInt16},   {"int16", PlyType::kInt16},
      {"ushort", PlyType::kUInt16}, {"uint16", PlyType::kUInt16}, {"int", PlyType::kInt32},
      {"int32", PlyType::kInt32},   {"uint", PlyType::kUInt32},   {"uint32", PlyType::kUInt32},
      {"float", PlyType::kFloat32}, {"float32", PlyType::kFloat32}, {"double", PlyType::kFloat64},
      {"float64", PlyType::kFloat64}};
  auto it = kTypes.find(s);
  if (it == kTypes.end()) return false;
  *t = it->second;
  return true;
}

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;
  bool is_list = false;
  PlyType count_type = PlyType::kUInt8;
};

struct PlyElement {
  std::string name;
  size_t count = 0;
  std::vector<PlyProperty> properties;
};

double Decode(const char* p, PlyType t) {
  switch (t) {
    case PlyType::kInt8: { int8_t v; std::memcpy(&v, p, 1); return v; }
    case PlyType::kUInt8: { uint8_t v; std::memcpy(&v, p, 1); return v; }
    case PlyType::kInt16: { int16_t v; std::memcpy(&v, p, 2); return v; }
    case PlyType::kUInt16: { uint16_t v; std::memcpy(&v, p, 2); return v; }
    case PlyType::kInt32: { int32_t v; std::memcpy(&v, p, 4); return v; }
    case PlyType::kUInt32: { uint32_t v; std::memcpy(&v, p, 4); return v; }
    case PlyType::kFloat32: { float v; std::memcpy(&v, p, 4); return v; }
    case PlyType::kFloat64: { double v; std::memcpy(&v, p, 8); return v; }
  }
  return 0;
}

// Reads values one by one from either encoding.
class PlyValueReader {
 public:
  PlyValueReader(std::istream& in, bool binary, std::string source)
      : in_(in), binary_(binary), source_(std::move(source)) {}
  double Read(PlyType t) {
    if (binary_) {
      char buf[8];
      if (!in_.read(buf, TypeSize(t))) Truncated();
      return Decode(buf, t);
    }
    double v;
    if (!(in_ >> v)) Truncated();
    return v;
  }
  [[noreturn]] void Truncated() const {
    ThrowError("PLY '", source_, "' ends before all elements declared in its header were read; ",
               "the file is truncated or corrupt.");
  }

 private:
  std::istream& in_;
  bool binary_;
  std::string source_;
};

}  // namespace

TriangleMesh ReadPly(std::istream& in, const std::string& source) {
  in.imbue(std::locale::classic());
  std::string line;
  if (!std::getline(in, line) || line.rfind("ply", 0) != 0) {
    ThrowError("'", source, "' is not a PLY file (it does not start with 'ply').");
  }
  bool binary = false;
  std::vector<PlyElement> elements;
  const auto fail = [&](const std::string& what) {
    ThrowError("PLY '", source, "': ", what, "; the header is malformed.");
  };
  while (true) {
    if (!std::getline(in, line)) fail("no end_header line");
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream s(line);
    std::string tag;
    s >> tag;
    if (tag == "format") {
      std::string format;
      s >> format;
      if (format == "binary_little_endian") binary = true;
      else if (format == "ascii") binary = false;
      else fail(StrCat("format '", format, "' is not supported (ascii, binary_little_endian)"));
    } else if (tag == "element") {
      PlyElement e;
      if (!(s >> e.name >> e.count)) fail("bad element line");
      elements.push_back(e);
    } else if (tag == "property") {
      if (elements.empty()) fail("property before any element");
      PlyProperty p;
      std::string type;
      s >> type;
      if (type == "list") {
        std::string count_type, item_type;
        s >> count_type >> item_type >> p.name;
        p.is_list = true;
        if (!ParseType(count_type, &p.count_type) || !ParseType(item_type, &p.type)) {
          fail("unknown list type");
        }
      } else {
        if (!ParseType(type, &p.type)) fail(StrCat("unknown type '", type, "'"));
        s >> p.name;
      }
      elements.back().properties.push_back(p);
    } else if (tag == "end_header") {
      break;
    }
  }

  TriangleMesh mesh;
  PlyValueReader reader(in, binary, source);
  for (const PlyElement& e : elements) {
    if (e.count > (size_t{1} << 31)) fail("an element count is implausibly large");
    const bool is_vertex = e.name == "vertex";
    const bool is_face = e.name == "face";
    int ix = -1, iy = -1, iz = -1, inx = -1, iny = -1, inz = -1, ir = -1, ig = -1, ib = -1,
        iprior = -1;
    for (size_t i = 0; i < e.properties.size(); ++i) {
      const std::string& n = e.properties[i].name;
      const int k = static_cast<int>(i);
      if (n == "x") ix = k; else if (n == "y") iy = k; else if (n == "z") iz = k;
      else if (n == "nx") inx = k; else if (n == "ny") iny = k; else if (n == "nz") inz = k;
      else if (n == "red" || n == "r") ir = k; else if (n == "green" || n == "g") ig = k;
      else if (n == "blue" || n == "b") ib = k;
      else if (n == "prior") iprior = k;
    }
    if (is_vertex && (ix < 0 || iy < 0 || iz < 0)) fail("vertex element without x, y, z");
    const bool has_normals = inx >= 0 && iny >= 0 && inz >= 0;
    const bool has_colors = ir >= 0 && ig >= 0 && ib >= 0;
    std::vector<double> values(e.properties.size());
    for (size_t item = 0; item < e.count; ++item) {
      std::vector<int> list;
      for (size_t i = 0; i < e.properties.size(); ++i) {
        const PlyProperty& p = e.properties[i];
        if (p.is_list) {
          const double n = reader.Read(p.count_type);
          if (n < 0 || n > 1024) fail("a list is longer than 1024 items");
          list.clear();
          for (int j = 0; j < static_cast<int>(n); ++j) {
            list.push_back(static_cast<int>(reader.Read(p.type)));
          }
        } else {
          values[i] = reader.Read(p.type);
        }
      }
      if (is_vertex) {
        mesh.vertices.emplace_back(values[ix], values[iy], values[iz]);
        if (has_normals) mesh.normals.emplace_back(values[inx], values[iny], values[inz]);
        if (iprior >= 0) mesh.prior.push_back(values[iprior] != 0 ? 1 : 0);
        if (has_colors) {
          const float scale = e.properties[ir].type == PlyType::kFloat32 ||
                                      e.properties[ir].type == PlyType::kFloat64
                                  ? 1.0f
                                  : 1.0f / 255.0f;
          mesh.colors.emplace_back(values[ir] * scale, values[ig] * scale, values[ib] * scale);
        }
      } else if (is_face) {
        for (size_t j = 2; j < list.size(); ++j) {
          mesh.faces.emplace_back(list[0], list[j - 1], list[j]);
        }
      }
    }
  }
  mesh.Check(source);
  return mesh;
}

TriangleMesh ReadPlyFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) ThrowError("Cannot open '", path, "': the file does not exist or is not readable.");
  return ReadPly(in, path);
}

void WritePly(const TriangleMesh& mesh, std::ostream& out, bool binary) {
  out.imbue(std::locale::classic());
  out << "ply\nformat " << (binary ? "binary_little_endian" : "ascii") << " 1.0\n"
      << "comment written by facemvs\n"
      << "element vertex " << mesh.vertices.size() << "\n"
      << "property float x\nproperty float y\nproperty float z\n";
  if (mesh.HasNormals()) out << "property float nx\nproperty float ny\nproperty float nz\n";
  if (mesh.HasColors()) out << "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  const bool has_prior = !mesh.prior.empty();
  if (has_prior) out << "property uchar prior\n";
  if (!mesh.faces.empty()) {
    out << "element face " << mesh.faces.size() << "\nproperty list uchar int vertex_indices\n";
  }
  out << "end_header\n";
  out.precision(9);
  const auto to_byte = [](float c) {
    return static_cast<uint8_t>(std::lround(std::clamp(c, 0.0f, 1.0f) * 255.0f));
  };
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    float f[6];
    int nf = 0;
    for (int c = 0; c < 3; ++c) f[nf++] = mesh.vertices[i][c];
    if (mesh.HasNormals()) {
      for (int c = 0; c < 3; ++c) f[nf++] = mesh.normals[i][c];
    }
    uint8_t rgb[3] = {0, 0, 0};
    if (mesh.HasColors()) {
      for (int c = 0; c < 3; ++c) rgb[c] = to_byte(mesh.colors[i][c]);
    }
    if (binary) {
      out.write(reinterpret_cast<const char*>(f), sizeof(float) * nf);
      if (mesh.HasColors()) out.write(reinterpret_cast<const char*>(rgb), 3);
      if (has_prior) out.write(reinterpret_cast<const char*>(&mesh.prior[i]), 1);
    } else {
      for (int k = 0; k < nf; ++k) out << (k ? " " : "") << f[k];
      if (mesh.HasColors()) out << " " << int(rgb[0]) << " " << int(rgb[1]) << " " << int(rgb[2]);
      if (has_prior) out << " " << int(mesh.prior[i]);
      out << "\n";
    }
  }
  for (const auto& face : mesh.faces) {
    if (binary) {
      const uint8_t n = 3;
      const int32_t idx[3] = {face[0], face[1], face[2]};
      out.write(reinterpret_cast<const char*>(&n), 1);
      out.write(reinterpret_cast<const char*>(idx), sizeof(idx));
    } else {
      out << "3 " << face[0] << " " << face[1] << " " << face[2] << "\n";
    }
  }
}

void WritePlyFile(const TriangleMesh& mesh, const std::string& path, bool binary) {
  WriteStreamAtomic(path, [&](std::ostream& out) { WritePly(mesh, out, binary); }, true);
}

}  // namespace facemvs
