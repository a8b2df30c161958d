#include <cmath>
#include <fstream>
#include <locale>
#include <sstream>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/mesh_io.h"

namespace facemvs {
namespace {

// Parses "v", "v/vt", "v//vn", "v/vt/vn"; OBJ indices are 1-based, negative ones relative.
bool ParseCorner(const std::string& token, int nv, int nt, int* v, int* vt) {
  *vt = -1;
  const auto slash = token.find('/');
  try {
    size_t used = 0;
    int iv = std::stoi(token.substr(0, slash), &used);
    *v = iv > 0 ? iv - 1 : nv + iv;
    if (slash != std::string::npos) {
      const auto slash2 = token.find('/', slash + 1);
      const std::string t = token.substr(slash + 1, slash2 == std::string::npos
                                                        ? std::string::npos
                                                        : slash2 - slash - 1);
      if (!t.empty()) {
        int it = std::stoi(t);
        *vt = it > 0 ? it - 1 : nt + it;
      }
    }
  } catch (const std::exception&) {
    return false;
  }
  return true;
}

}  // namespace

TriangleMesh ReadObj(std::istream& in, const std::string& source, std::string* mtllib) {
  TriangleMesh mesh;
  std::vector<Eigen::Vector3f> vertex_normals_unused;
  std::string line;
  int line_number = 0;
  bool any_texcoord_face = false, any_plain_face = false;
  const auto fail = [&](const std::string& what) {
    ThrowError(source, " line ", line_number, ": ", what, "; the OBJ file is malformed.");
  };
  while (std::getline(in, line)) {
    ++line_number;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream s(line);
    s.imbue(std::locale::classic());
    std::string tag;
    s >> tag;
    if (tag == "v") {
      Eigen::Vector3f v;
      if (!(s >> v.x() >> v.y() >> v.z()) || !v.allFinite()) fail("bad vertex");
      mesh.vertices.push_back(v);
      Eigen::Vector3f c;
      if (s >> c.x() >> c.y() >> c.z()) mesh.colors.push_back(c);
    } else if (tag == "vt") {
      Eigen::Vector2f t;
      if (!(s >> t.x() >> t.y()) || !t.allFinite()) fail("bad texture coordinate");
      mesh.texcoords.push_back(t);
    } else if (tag == "vn") {
      Eigen::Vector3f n;
      if (!(s >> n.x() >> n.y() >> n.z())) fail("bad normal");
      vertex_normals_unused.push_back(n);
    } else if (tag == "f") {
      std::vector<int> vs, ts;
      std::string token;
      const int nv = static_cast<int>(mesh.vertices.size());
      const int nt = static_cast<int>(mesh.texcoords.size());
      while (s >> token) {
        int v, vt;
        if (!ParseCorner(token, nv, nt, &v, &vt)) fail(StrCat("bad face corner '", token, "'"));
        if (v < 0 || v >= nv) {
          fail(StrCat("face refers to vertex ", v + 1, " but only ", nv, " are defined"));
        }
        if (vt >= nt) {
          fail(StrCat("face refers to texture coordinate ", vt + 1, " but only ", nt,
                      " are defined"));
        }
        vs.push_back(v);
        ts.push_back(vt);
      }
      if (vs.size() < 3) fail("a face needs at least 3 corners");
      const bool textured = ts[0] >= 0;
      for (size_t i = 2; i < vs.size(); ++i) {
        mesh.faces.emplace_back(vs[0], vs[i - 1], vs[i]);
        if (textured) {
          if (ts[i - 1] < 0 || ts[i] < 0) fail("a face mixes corners with and without UVs");
          mesh.face_texcoords.emplace_back(ts[0], ts[i - 1], ts[i]);
        }
      }
      (textured ? any_texcoord_face : any_plain_face) = true;
    } else if (tag == "mtllib") {
      std::string name;
      std::getline(s >> std::ws, name);
      if (mtllib) *mtllib = name;
    }
  }
  if (any_texcoord_face && any_plain_face) mesh.face_texcoords.clear();
  if (mesh.colors.size() != mesh.vertices.size()) mesh.colors.clear();
  // OBJ normals are indexed per corner; we keep per-vertex normals computed from geometry.
  if (!vertex_normals_unused.empty() && !mesh.faces.empty()) mesh.ComputeVertexNormals();
  mesh.Check(source);
  return mesh;
}

TriangleMesh ReadObjFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) ThrowError("Cannot open mesh '", path, "': the file does not exist or is not readable.");
  std::string mtllib;
  TriangleMesh mesh = ReadObj(in, path, &mtllib);
  if (mtllib.empty()) return mesh;
  const std::string mtl_path = JoinPath(ParentPath(path), mtllib);
  std::ifstream mtl(mtl_path);
  if (!mtl) {
    ThrowError("Mesh '", path, "' names material library '", mtllib,
               "' which cannot be opened; put it beside the OBJ or remove the mtllib line.");
  }
  std::string line;
  while (std::getline(mtl, line)) {
    std::istringstream s(line);
    std::string tag;
    s >> tag;
    if (tag != "map_Kd") continue;
    std::string name;
    std::getline(s >> std::ws, name);
    while (!name.empty() && (name.back() == '\r' || name.back() == ' ')) name.pop_back();
    const std::string tex_path = JoinPath(ParentPath(mtl_path), name);
    if (!FileExists(tex_path)) {
      ThrowError("Texture '", tex_path, "' named by '", mtl_path,
                 "' is missing; put the image beside the MTL file.");
    }
    mesh.texture = ReadImage(tex_path);
    mesh.texture_name = name;
    break;
  }
  return mesh;
}

void WriteObjFile(const TriangleMesh& mesh, const std::string& path) {
  const std::string stem = FileStem(path);
  const std::string dir = ParentPath(path);
  const bool textured = mesh.HasTexture();
  const std::string tex_name =
      mesh.texture_name.empty() ? stem + ".png"
                                : FileStem(mesh.texture_name) + ".png";
  if (textured) {
    WriteImage(JoinPath(dir, tex_name), mesh.texture);
    WriteStreamAtomic(JoinPath(dir, stem + ".mtl"), [&](std::ostream& out) {
      out << "newmtl material0\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nillum 1\nmap_Kd " << tex_name
          << "\n";
    });
  }
  WriteStreamAtomic(path, [&](std::ostream& out) {
    out.precision(9);
    out << "# written by facemvs\n";
    if (textured) out << "mtllib " << stem << ".mtl\nusemtl material0\n";
    for (size_t i = 0; i < mesh.vertices.size(); ++i) {
      const auto& v = mesh.vertices[i];
      out << "v " << v.x() << " " << v.y() << " " << v.z();
      if (mesh.HasColors()) {
        const auto& c = mesh.colors[i];
        out << " " << c.x() << " " << c.y() << " " << c.z();
      }
      out << "\n";
    }
    if (textured) {
      for (const auto& t : mesh.texcoords) out << "vt " << t.x() << " " << t.y() << "\n";
    }
    if (mesh.HasNormals()) {
      for (const auto& n : mesh.normals) out << "vn " << n.x() << " " << n.y() << " " << n.z() << "\n";
    }
    for (size_t f = 0; f < mesh.faces.size(); ++f) {
      out << "f";
      for (int c = 0; c < 3; ++c) {
        const int v = mesh.faces[f][c] + 1;
        out << " " << v;
        if (textured) {
          out << "/" << mesh.face_texcoords[f][c] + 1;
          if (mesh.HasNormals()) out << "/" << v;
        } else if (mesh.HasNormals()) {
          out << "//" << v;
        }
      }
      out << "\n";
    }
  });
}

TriangleMesh ReadMeshFile(const std::string& path) {
  const std::string ext = FileExtensionLower(path);
  if (ext == ".obj") return ReadObjFile(path);
  if (ext == ".ply") return ReadPlyFile(path);
  ThrowError("Mesh '", path, "' has extension '", ext, "'; facemvs reads .obj and .ply.");
}

void WriteMeshFile(const TriangleMesh& mesh, const std::string& path) {
  const std::string ext = FileExtensionLower(path);
  if (ext == ".obj") return WriteObjFile(mesh, path);
  if (ext == ".ply") return WritePlyFile(mesh, path);
  ThrowError("Cannot write mesh '", path, "': use a .obj or .ply file name.");
}

}  // namespace facemvs
