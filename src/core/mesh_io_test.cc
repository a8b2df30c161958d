#include "facemvs/core/mesh_io.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <sstream>

#include "expect_error.h"
#include "facemvs/core/dense_io.h"
#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/gltf_io.h"

namespace facemvs {
namespace {

TriangleMesh MakeMesh() {
  TriangleMesh mesh;
  mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0.5f}};
  mesh.faces = {{0, 1, 2}, {1, 3, 2}};
  mesh.colors = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 1}};
  mesh.prior = {0, 1, 0, 1};
  mesh.ComputeVertexNormals();
  return mesh;
}

TEST(Ply, BinaryAndAsciiRoundTrip) {
  const TriangleMesh mesh = MakeMesh();
  for (bool binary : {true, false}) {
    std::stringstream buffer;
    WritePly(mesh, buffer, binary);
    const TriangleMesh back = ReadPly(buffer, "test.ply");
    ASSERT_EQ(back.vertices.size(), 4u);
    ASSERT_EQ(back.faces.size(), 2u);
    for (int i = 0; i < 4; ++i) {
      EXPECT_NEAR((back.vertices[i] - mesh.vertices[i]).norm(), 0, 1e-6);
      EXPECT_NEAR((back.normals[i] - mesh.normals[i]).norm(), 0, 1e-6);
      EXPECT_NEAR((back.colors[i] - mesh.colors[i]).norm(), 0, 1e-6);
    }
    EXPECT_EQ(back.faces[1], mesh.faces[1]);
    EXPECT_EQ(back.prior, mesh.prior);
  }
}

TEST(Ply, TruncatedBodyIsAnError) {
  std::stringstream buffer;
  WritePly(MakeMesh(), buffer, true);
  std::string bytes = buffer.str();
  bytes.resize(bytes.size() - 7);
  std::istringstream in(bytes);
  EXPECT_THROW(ReadPly(in, "t.ply"), Error);
  std::istringstream not_ply("obj\n");
  EXPECT_THROW(ReadPly(not_ply, "n.ply"), Error);
}

TEST(Obj, ParsesFansNegativeIndicesAndTexcoords) {
  std::istringstream in(
      "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
      "f 1/1 2/2 3/3 4/4\nf -4/-4 -2/-2 -1/-1\n");
  const TriangleMesh mesh = ReadObj(in, "q.obj", nullptr);
  EXPECT_EQ(mesh.faces.size(), 3u);
  EXPECT_EQ(mesh.face_texcoords.size(), 3u);
  EXPECT_EQ(mesh.faces[2], Eigen::Vector3i(0, 2, 3));
}

TEST(Obj, OutOfRangeIndexIsAnError) {
  std::istringstream in("v 0 0 0\nv 1 0 0\nf 1 2 3\n");
  ExpectErrorContaining([&] { ReadObj(in, "bad.obj", nullptr); }, "line 3");
}

TEST(Obj, FileRoundTripWithTexture) {
  const std::string dir = (std::filesystem::temp_directory_path() / "facemvs_obj_test").string();
  CreateDirs(dir);
  TriangleMesh mesh = MakeMesh();
  mesh.colors.clear();
  mesh.texcoords = {{0, 0}, {1, 0}, {0, 1}, {1, 1}};
  mesh.face_texcoords = {{0, 1, 2}, {1, 3, 2}};
  mesh.texture = cv::Mat(8, 8, CV_8UC3, cv::Scalar(10, 20, 30));
  const std::string path = JoinPath(dir, "m.obj");
  WriteObjFile(mesh, path);
  const TriangleMesh back = ReadObjFile(path);
  EXPECT_EQ(back.faces.size(), 2u);
  EXPECT_TRUE(back.HasTexture());
  EXPECT_EQ(back.texture.at<cv::Vec3b>(3, 3), cv::Vec3b(10, 20, 30));
  std::filesystem::remove_all(dir);
}

// The GLB container: header, a JSON chunk describing accessors that fit the BIN chunk, and
// vertices split where a corner's texture coordinate differs (a seam).
TEST(Glb, ContainerAndSeamSplit) {
  TriangleMesh mesh = MakeMesh();
  mesh.texcoords = {{0, 0}, {1, 0}, {0, 1}, {1, 1}, {0.5f, 0.5f}};
  mesh.face_texcoords = {{0, 1, 2}, {4, 3, 2}};  // vertex 1 has two texcoords
  mesh.texture = cv::Mat(8, 8, CV_8UC3, cv::Scalar(10, 20, 30));
  std::stringstream out;
  WriteGlb(mesh, out);
  const std::string bytes = out.str();
  const auto u32 = [&](size_t at) {
    uint32_t v;
    std::memcpy(&v, bytes.data() + at, 4);
    return v;
  };
  ASSERT_GE(bytes.size(), 28u);
  EXPECT_EQ(bytes.substr(0, 4), "glTF");
  EXPECT_EQ(u32(4), 2u);
  EXPECT_EQ(u32(8), bytes.size());
  const uint32_t json_length = u32(12);
  EXPECT_EQ(u32(16), 0x4E4F534Au);
  EXPECT_EQ(json_length % 4, 0u);
  const auto gltf = nlohmann::json::parse(bytes.substr(20, json_length));
  const uint32_t bin_length = u32(20 + json_length);
  EXPECT_EQ(u32(24 + json_length), 0x004E4942u);
  EXPECT_EQ(28 + json_length + bin_length, bytes.size());
  EXPECT_EQ(gltf["buffers"][0]["byteLength"].get<uint32_t>(), bin_length);
  const auto& attributes = gltf["meshes"][0]["primitives"][0]["attributes"];
  EXPECT_EQ(gltf["accessors"][attributes["POSITION"].get<int>()]["count"].get<int>(), 5);
  EXPECT_EQ(gltf["accessors"][attributes["TEXCOORD_0"].get<int>()]["count"].get<int>(), 5);
  for (const auto& view : gltf["bufferViews"]) {
    EXPECT_EQ(view["byteOffset"].get<uint32_t>() % 4, 0u);
    EXPECT_LE(view["byteOffset"].get<uint32_t>() + view["byteLength"].get<uint32_t>(), bin_length);
  }
  EXPECT_EQ(gltf["images"][0]["mimeType"], "image/png");
}

TEST(DenseMap, RoundTripOneAndThreeChannels) {
  cv::Mat depth(3, 5, CV_32F);
  cv::randu(depth, 0.1, 2.0);
  cv::Mat normals(3, 5, CV_32FC3);
  cv::randu(normals, -1, 1);
  for (const cv::Mat& m : {depth, normals}) {
    std::stringstream buffer;
    WriteDenseMap(m, buffer);
    EXPECT_EQ(buffer.str().rfind("5&3&", 0), 0u);
    const cv::Mat back = ReadDenseMap(buffer, "m.bin");
    EXPECT_EQ(cv::norm(back, m, cv::NORM_INF), 0.0);
  }
}

TEST(DenseMap, TruncatedAndHugeHeadersRefused) {
  cv::Mat depth(300, 500, CV_32F);
  cv::randu(depth, 0.1, 2.0);
  std::stringstream buffer;
  WriteDenseMap(depth, buffer);
  const std::string bytes = buffer.str();
  std::stringstream truncated(bytes.substr(0, bytes.size() - 1));
  ExpectErrorContaining([&] { ReadDenseMap(truncated, "m.bin"); }, "is truncated");
  // 16384 x 16384 x 3 announced (3 GB), a few bytes there.
  std::stringstream huge("16384&16384&3&abcdefgh");
  ExpectErrorContaining([&] { ReadDenseMap(huge, "huge.bin"); }, "announces 16384x16384x3");
  std::stringstream wrong("16384&16385&3&abcdefgh");
  ExpectErrorContaining([&] { ReadDenseMap(wrong, "wrong.bin"); }, "invalid size");
}

TEST(Visibility, RoundTripAndTruncation) {
  const PointVisibility vis = {{0, 3, 7}, {}, {2}};
  std::stringstream buffer;
  WriteVisibility(vis, buffer);
  EXPECT_EQ(ReadVisibility(buffer, "v.vis"), vis);
  const std::string bytes = buffer.str();
  std::stringstream truncated(bytes.substr(0, bytes.size() - 2));
  ExpectErrorContaining([&] { ReadVisibility(truncated, "v.vis"); }, "truncated");
}

TEST(AtomicOutput, UncommittedWriteLeavesNothing) {
  const std::string dir = (std::filesystem::temp_directory_path() / "facemvs_atomic").string();
  CreateDirs(dir);
  const std::string path = JoinPath(dir, "out.txt");
  {
    AtomicOutputFile file(path);
    file.stream() << "partial";
  }
  EXPECT_FALSE(FileExists(path));
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir),
                          std::filesystem::directory_iterator()),
            0);
  EXPECT_THROW(AtomicOutputFile(JoinPath(dir, "missing/out.txt")), Error);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace facemvs
