#include <cmath>
#include <cstring>
#include <fstream>
#include <istream>
#include <ostream>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/sparse_model.h"

namespace facemvs {
namespace {

// COLMAP's numeric camera model ids.
int ModelId(CameraModel m) {
  switch (m) {
    case CameraModel::kSimplePinhole: return 0;
    case CameraModel::kPinhole: return 1;
    case CameraModel::kSimpleRadial: return 2;
    case CameraModel::kRadial: return 3;
    case CameraModel::kOpenCV: return 4;
    case CameraModel::kFullOpenCV: return 6;
  }
  return -1;
}

class BinaryReader {
 public:
  BinaryReader(std::istream& in, std::string source) : in_(in), source_(std::move(source)) {
    const auto here = in_.tellg();
    in_.seekg(0, std::ios::end);
    size_ = static_cast<int64_t>(in_.tellg() - here);
    in_.seekg(here);
  }
  template <typename T>
  T Read() {
    T value;
    if (!in_.read(reinterpret_cast<char*>(&value), sizeof(T))) Truncated();
    consumed_ += sizeof(T);
    return value;
  }
  double ReadFinite(const char* what) {
    const double v = Read<double>();
    if (!std::isfinite(v)) Fail(StrCat(what, " is not a finite number"));
    return v;
  }
  std::string ReadString() {
    std::string s;
    char c;
    while (true) {
      if (!in_.get(c)) Truncated();
      ++consumed_;
      if (c == '\0') break;
      s += c;
      if (s.size() > 4096) Fail("an image name is longer than 4096 bytes");
    }
    return s;
  }
  // A count of items of at least `item_bytes` each must fit in what is left of the file.
  uint64_t ReadCount(int item_bytes) {
    const uint64_t n = Read<uint64_t>();
    if (n > static_cast<uint64_t>(size_ - consumed_) / static_cast<uint64_t>(item_bytes)) {
      Fail(StrCat("announces ", n, " items, more than the file can hold"));
    }
    return n;
  }
  [[noreturn]] void Truncated() const {
    ThrowError("COLMAP binary file '", source_, "' is truncated; re-export the model.");
  }
  [[noreturn]] void Fail(const std::string& what) const {
    ThrowError("COLMAP binary file '", source_, "' ", what, "; the file is corrupt.");
  }

 private:
  std::istream& in_;
  std::string source_;
  int64_t size_ = 0;
  int64_t consumed_ = 0;
};

template <typename T>
void Put(std::ostream& out, T value) {
  out.write(reinterpret_cast<const char*>(&value), sizeof(T));
}

}  // namespace

void ReadCamerasBinary(std::istream& in, SparseModel* model, const std::string& source) {
  BinaryReader r(in, source);
  const uint64_t n = r.ReadCount(24);
  for (uint64_t i = 0; i < n; ++i) {
    Camera c;
    c.camera_id = static_cast<int>(r.Read<uint32_t>());
    const int id = r.Read<int32_t>();
    bool known = false;
    for (CameraModel m : {CameraModel::kSimplePinhole, CameraModel::kPinhole,
                          CameraModel::kSimpleRadial, CameraModel::kRadial, CameraModel::kOpenCV,
                          CameraModel::kFullOpenCV}) {
      if (ModelId(m) == id) c.model = m, known = true;
    }
    if (!known) r.Fail(StrCat("uses camera model id ", id, ", which facemvs does not support"));
    const uint64_t w = r.Read<uint64_t>(), h = r.Read<uint64_t>();
    if (w > 1000000 || h > 1000000) r.Fail("holds an implausible image size");
    c.width = static_cast<int>(w);
    c.height = static_cast<int>(h);
    for (int k = 0; k < CameraModelNumParams(c.model); ++k) c.params.push_back(r.ReadFinite("a parameter"));
    try {
      c.Check();
    } catch (const Error& e) {
      r.Fail(e.what());
    }
    model->cameras[c.camera_id] = c;
  }
}

void ReadImagesBinary(std::istream& in, SparseModel* model, const std::string& source) {
  BinaryReader r(in, source);
  const uint64_t n = r.ReadCount(64);
  for (uint64_t i = 0; i < n; ++i) {
    Image image;
    image.image_id = static_cast<int>(r.Read<uint32_t>());
    double q[4], t[3];
    for (double& v : q) v = r.ReadFinite("a rotation");
    for (double& v : t) v = r.ReadFinite("a translation");
    const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (std::abs(norm - 1) > 1e-3) r.Fail("holds a rotation quaternion not of unit length");
    image.cam_from_world.rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
    image.cam_from_world.translation = Eigen::Vector3d(t[0], t[1], t[2]);
    image.camera_id = static_cast<int>(r.Read<uint32_t>());
    image.name = r.ReadString();
    const uint64_t np = r.ReadCount(24);
    image.points2D.resize(np);
    for (auto& p : image.points2D) {
      p.xy.x() = r.Read<double>();
      p.xy.y() = r.Read<double>();
      p.point3D_id = r.Read<int64_t>();  // COLMAP's invalid id (max uint64) reads as -1
    }
    model->images[image.image_id] = std::move(image);
  }
}

void ReadPoints3DBinary(std::istream& in, SparseModel* model, const std::string& source) {
  BinaryReader r(in, source);
  const uint64_t n = r.ReadCount(43);
  for (uint64_t i = 0; i < n; ++i) {
    Point3D p;
    p.point3D_id = static_cast<int64_t>(r.Read<uint64_t>());
    for (int k = 0; k < 3; ++k) p.xyz[k] = r.ReadFinite("a point coordinate");
    for (int k = 0; k < 3; ++k) p.color[k] = r.Read<uint8_t>();
    p.error = r.Read<double>();
    const uint64_t length = r.ReadCount(8);
    p.track.resize(length);
    for (auto& e : p.track) {
      e.image_id = static_cast<int>(r.Read<uint32_t>());
      e.point2D_idx = static_cast<int>(r.Read<uint32_t>());
    }
    model->points3D[p.point3D_id] = std::move(p);
  }
}

void WriteCamerasBinary(const SparseModel& model, std::ostream& out) {
  Put<uint64_t>(out, model.cameras.size());
  for (const auto& [id, c] : model.cameras) {
    Put<uint32_t>(out, static_cast<uint32_t>(id));
    Put<int32_t>(out, ModelId(c.model));
    Put<uint64_t>(out, static_cast<uint64_t>(c.width));
    Put<uint64_t>(out, static_cast<uint64_t>(c.height));
    for (double v : c.params) Put<double>(out, v);
  }
}

void WriteImagesBinary(const SparseModel& model, std::ostream& out) {
  Put<uint64_t>(out, model.images.size());
  for (const auto& [id, image] : model.images) {
    Put<uint32_t>(out, static_cast<uint32_t>(id));
    const auto& q = image.cam_from_world.rotation;
    for (double v : {q.w(), q.x(), q.y(), q.z()}) Put<double>(out, v);
    for (int k = 0; k < 3; ++k) Put<double>(out, image.cam_from_world.translation[k]);
    Put<uint32_t>(out, static_cast<uint32_t>(image.camera_id));
    out.write(image.name.c_str(), static_cast<std::streamsize>(image.name.size() + 1));
    Put<uint64_t>(out, image.points2D.size());
    for (const auto& p : image.points2D) {
      Put<double>(out, p.xy.x());
      Put<double>(out, p.xy.y());
      Put<int64_t>(out, p.point3D_id);
    }
  }
}

void WritePoints3DBinary(const SparseModel& model, std::ostream& out) {
  Put<uint64_t>(out, model.points3D.size());
  for (const auto& [id, p] : model.points3D) {
    Put<uint64_t>(out, static_cast<uint64_t>(id));
    for (int k = 0; k < 3; ++k) Put<double>(out, p.xyz[k]);
    for (int k = 0; k < 3; ++k) Put<uint8_t>(out, p.color[k]);
    Put<double>(out, p.error);
    Put<uint64_t>(out, p.track.size());
    for (const auto& e : p.track) {
      Put<uint32_t>(out, static_cast<uint32_t>(e.image_id));
      Put<uint32_t>(out, static_cast<uint32_t>(e.point2D_idx));
    }
  }
}

SparseModel ReadSparseModelBinary(const std::string& dir) {
  SparseModel model;
  const auto read = [&](const char* name, auto reader, bool required) {
    const std::string path = JoinPath(dir, name);
    std::ifstream in(path, std::ios::binary);
    if (!in) {
      if (!required) return;
      ThrowError("Cannot open '", path, "': a COLMAP binary model needs cameras.bin, images.bin ",
                 "and points3D.bin.");
    }
    reader(in, &model, path);
  };
  read("cameras.bin", ReadCamerasBinary, true);
  read("images.bin", ReadImagesBinary, true);
  read("points3D.bin", ReadPoints3DBinary, false);
  model.Check();
  return model;
}

void WriteSparseModelBinary(const SparseModel& model, const std::string& dir) {
  CreateDirs(dir);
  WriteStreamAtomic(JoinPath(dir, "cameras.bin"),
                    [&](std::ostream& out) { WriteCamerasBinary(model, out); }, true);
  WriteStreamAtomic(JoinPath(dir, "images.bin"),
                    [&](std::ostream& out) { WriteImagesBinary(model, out); }, true);
  WriteStreamAtomic(JoinPath(dir, "points3D.bin"),
                    [&](std::ostream& out) { WritePoints3DBinary(model, out); }, true);
}

SparseModel ReadSparseModel(const std::string& dir) {
  if (FileExists(JoinPath(dir, "cameras.txt"))) return ReadSparseModelText(dir);
  if (FileExists(JoinPath(dir, "cameras.bin"))) return ReadSparseModelBinary(dir);
  ThrowError("'", dir, "' holds no COLMAP model (cameras.txt or cameras.bin); point to the folder ",
             "with cameras, images and points3D.");
}

}  // namespace facemvs
