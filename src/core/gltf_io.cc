#include "facemvs/core/gltf_io.h"

#include <cstring>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <ostream>
#include <vector>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {
namespace {

void Append(std::vector<uint8_t>* bin, const void* data, size_t bytes) {
  const auto* p = static_cast<const uint8_t*>(data);
  bin->insert(bin->end(), p, p + bytes);
  while (bin->size() % 4 != 0) bin->push_back(0);
}

void WriteU32(std::ostream& out, uint32_t v) {
  const uint8_t b[4] = {uint8_t(v), uint8_t(v >> 8), uint8_t(v >> 16), uint8_t(v >> 24)};
  out.write(reinterpret_cast<const char*>(b), 4);
}

}  // namespace

void WriteGlb(const TriangleMesh& mesh, std::ostream& out) {
  mesh.Check();
  if (mesh.faces.empty()) ThrowError("glTF export needs a mesh with faces.");
  const bool textured = mesh.HasTexture();
  // glTF has one index per vertex: split vertices where a face corner's texcoord differs.
  std::vector<float> positions, normals, uvs;
  std::vector<uint32_t> indices;
  std::map<std::pair<int, int>, uint32_t> corner_vertex;
  TriangleMesh with_normals;
  const TriangleMesh* m = &mesh;
  if (!mesh.HasNormals()) {
    with_normals = mesh;
    with_normals.ComputeVertexNormals();
    m = &with_normals;
  }
  for (size_t f = 0; f < m->faces.size(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const int v = m->faces[f][k];
      const int t = textured ? m->face_texcoords[f][k] : -1;
      const auto [it, inserted] = corner_vertex.emplace(std::make_pair(v, t),
                                                        static_cast<uint32_t>(positions.size() / 3));
      if (inserted) {
        for (int c = 0; c < 3; ++c) positions.push_back(m->vertices[v][c]);
        Eigen::Vector3f n = m->normals[v];
        n = n.squaredNorm() > 1e-20f && n.allFinite() ? n.normalized() : Eigen::Vector3f(0, 0, 1);
        for (int c = 0; c < 3; ++c) normals.push_back(n[c]);
        if (textured) {
          // glTF's texture origin is the top-left corner: t = 1 - v of OBJ.
          uvs.push_back(m->texcoords[t].x());
          uvs.push_back(1.0f - m->texcoords[t].y());
        }
      }
      indices.push_back(it->second);
    }
  }
  const size_t count = positions.size() / 3;
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::max());
  Eigen::Vector3f hi = -lo;
  for (size_t i = 0; i < count; ++i) {
    const Eigen::Vector3f p(positions[3 * i], positions[3 * i + 1], positions[3 * i + 2]);
    lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  }

  std::vector<uint8_t> bin;
  nlohmann::json views = nlohmann::json::array(), accessors = nlohmann::json::array();
  const auto add_view = [&](const void* data, size_t bytes, int target) {
    nlohmann::json v = {{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", bytes}};
    if (target) v["target"] = target;
    Append(&bin, data, bytes);
    views.push_back(v);
    return static_cast<int>(views.size()) - 1;
  };
  const auto add_accessor = [&](int view, int component, size_t n, const char* type) {
    accessors.push_back({{"bufferView", view}, {"componentType", component}, {"count", n}, {"type", type}});
    return static_cast<int>(accessors.size()) - 1;
  };
  constexpr int kFloat = 5126, kUint = 5125, kArray = 34962, kElements = 34963;
  nlohmann::json attributes;
  attributes["POSITION"] = add_accessor(add_view(positions.data(), positions.size() * 4, kArray), kFloat, count, "VEC3");
  accessors.back()["min"] = {lo.x(), lo.y(), lo.z()};
  accessors.back()["max"] = {hi.x(), hi.y(), hi.z()};
  attributes["NORMAL"] = add_accessor(add_view(normals.data(), normals.size() * 4, kArray), kFloat, count, "VEC3");
  if (textured) {
    attributes["TEXCOORD_0"] = add_accessor(add_view(uvs.data(), uvs.size() * 4, kArray), kFloat, count, "VEC2");
  }
  const int index_accessor =
      add_accessor(add_view(indices.data(), indices.size() * 4, kElements), kUint, indices.size(), "SCALAR");

  nlohmann::json gltf;
  gltf["asset"] = {{"version", "2.0"}, {"generator", "facemvs"}};
  gltf["scene"] = 0;
  gltf["scenes"] = {{{"nodes", {0}}}};
  gltf["nodes"] = {{{"mesh", 0}, {"name", "face"}}};
  nlohmann::json primitive = {{"attributes", attributes}, {"indices", index_accessor}, {"mode", 4}};
  nlohmann::json material = {{"name", "face"},
                             {"pbrMetallicRoughness", {{"metallicFactor", 0.0}, {"roughnessFactor", 1.0}}},
                             {"extensions", {{"KHR_materials_unlit", nlohmann::json::object()}}}};
  if (textured) {
    std::vector<uint8_t> png;
    if (!cv::imencode(".png", mesh.texture, png)) ThrowError("Cannot encode the texture as PNG.");
    const int image_view = add_view(png.data(), png.size(), 0);
    gltf["images"] = {{{"bufferView", image_view}, {"mimeType", "image/png"}}};
    // Linear filtering with mipmaps; clamp, since charts never wrap.
    gltf["samplers"] = {{{"magFilter", 9729}, {"minFilter", 9987}, {"wrapS", 33071}, {"wrapT", 33071}}};
    gltf["textures"] = {{{"sampler", 0}, {"source", 0}}};
    material["pbrMetallicRoughness"]["baseColorTexture"] = {{"index", 0}};
  }
  primitive["material"] = 0;
  gltf["materials"] = {material};
  gltf["extensionsUsed"] = {"KHR_materials_unlit"};
  gltf["meshes"] = {{{"primitives", {primitive}}, {"name", "face"}}};
  gltf["accessors"] = accessors;
  gltf["bufferViews"] = views;
  gltf["buffers"] = {{{"byteLength", bin.size()}}};

  std::string json = gltf.dump();
  while (json.size() % 4 != 0) json.push_back(' ');
  const uint32_t total = 12 + 8 + static_cast<uint32_t>(json.size()) + 8 + static_cast<uint32_t>(bin.size());
  WriteU32(out, 0x46546C67);  // "glTF"
  WriteU32(out, 2);
  WriteU32(out, total);
  WriteU32(out, static_cast<uint32_t>(json.size()));
  WriteU32(out, 0x4E4F534A);  // "JSON"
  out.write(json.data(), static_cast<std::streamsize>(json.size()));
  WriteU32(out, static_cast<uint32_t>(bin.size()));
  WriteU32(out, 0x004E4942);  // "BIN\0"
  out.write(reinterpret_cast<const char*>(bin.data()), static_cast<std::streamsize>(bin.size()));
}

void WriteGlbFile(const TriangleMesh& mesh, const std::string& path) {
  WriteStreamAtomic(path, [&](std::ostream& out) { WriteGlb(mesh, out); }, true);
}

}  // namespace facemvs
