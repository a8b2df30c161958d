#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <istream>
#include <limits>
#include <locale>
#include <ostream>
#include <sstream>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/sparse_model.h"

namespace facemvs {

const Camera& SparseModel::CameraOf(const Image& image) const {
  auto it = cameras.find(image.camera_id);
  if (it == cameras.end()) {
    ThrowError("Image '", image.name, "' refers to camera ", image.camera_id,
               " which is not in cameras.txt.");
  }
  return it->second;
}

void SparseModel::Check() const {
  for (const auto& [id, camera] : cameras) camera.Check();
  for (const auto& [id, image] : images) CameraOf(image);
}

void RemoveImages(const std::set<int>& image_ids, SparseModel* model) {
  if (image_ids.empty()) return;
  for (const int id : image_ids) model->images.erase(id);
  for (auto it = model->points3D.begin(); it != model->points3D.end();) {
    auto& track = it->second.track;
    track.erase(
        std::remove_if(track.begin(), track.end(),
                       [&](const TrackElement& t) { return image_ids.count(t.image_id) > 0; }),
        track.end());
    if (track.empty()) {
      it = model->points3D.erase(it);
    } else {
      ++it;
    }
  }
  for (auto& [id, image] : model->images) {
    for (auto& p : image.points2D) {
      if (p.point3D_id >= 0 && !model->points3D.count(p.point3D_id)) p.point3D_id = -1;
    }
  }
}

bool EstimateCaptureFrame(const SparseModel& cameras, Eigen::Vector3d* head_center,
                          Eigen::Vector3d* forward) {
  if (cameras.images.size() < 2) return false;
  // Minimize the sum of squared distances to the optical axes: sum (I - d d^T) (x - c) = 0.
  Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero(), mean_center = Eigen::Vector3d::Zero();
  for (const auto& [id, image] : cameras.images) {
    const Eigen::Vector3d c = image.ProjectionCenter(), d = image.ViewingDirection();
    const Eigen::Matrix3d p = Eigen::Matrix3d::Identity() - d * d.transpose();
    a += p;
    b += p * c;
    mean_center += c;
  }
  mean_center /= static_cast<double>(cameras.images.size());
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(a, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d sigma = svd.singularValues();
  if (!(sigma(2) >= 1e-6 * sigma(0))) return false;
  *head_center = svd.solve(b);
  *forward = (mean_center - *head_center).normalized();
  return true;
}

namespace {

// Reads the next non-comment, non-empty line; counts lines for error messages.
class LineReader {
 public:
  LineReader(std::istream& in, std::string source) : in_(in), source_(std::move(source)) {}
  bool Next(std::string* line) {
    while (std::getline(in_, *line)) {
      ++line_number_;
      if (!line->empty() && line->back() == '\r') line->pop_back();
      const auto first = line->find_first_not_of(" \t");
      if (first == std::string::npos || (*line)[first] == '#') continue;
      return true;
    }
    return false;
  }
  // Next line, which must exist (images.txt has two lines per image).
  std::string NextRequired(const char* what) {
    std::string line;
    while (std::getline(in_, line)) {
      ++line_number_;
      if (!line.empty() && line.back() == '\r') line.pop_back();
      return line;
    }
    ThrowError(source_, " ends before ", what, " after line ", line_number_,
               "; the file is truncated.");
  }
  [[noreturn]] void Fail(const std::string& what) const {
    ThrowError(source_, " line ", line_number_, ": ", what,
               "; fix or regenerate the file (COLMAP text format).");
  }
  std::istringstream Stream(const std::string& line) const {
    std::istringstream s(line);
    s.imbue(std::locale::classic());
    return s;
  }

 private:
  std::istream& in_;
  std::string source_;
  int line_number_ = 0;
};

template <typename T>
T ReadValue(std::istringstream& s, const LineReader& reader, const char* what) {
  T value;
  if (!(s >> value)) reader.Fail(StrCat("expected ", what));
  if constexpr (std::is_floating_point_v<T>) {
    if (!std::isfinite(value)) reader.Fail(StrCat(what, " is not a finite number"));
  }
  return value;
}

void ExpectEnd(std::istringstream& s, const LineReader& reader) {
  std::string extra;
  if (s >> extra) reader.Fail(StrCat("unexpected extra value '", extra, "'"));
}

void SetupOut(std::ostream& out) {
  out.imbue(std::locale::classic());
  out.precision(std::numeric_limits<double>::max_digits10);
}

}  // namespace

void ReadCamerasText(std::istream& in, SparseModel* model, const std::string& source) {
  LineReader reader(in, source);
  std::string line;
  while (reader.Next(&line)) {
    auto s = reader.Stream(line);
    Camera camera;
    camera.camera_id = ReadValue<int>(s, reader, "CAMERA_ID");
    const auto model_name = ReadValue<std::string>(s, reader, "MODEL");
    try {
      camera.model = CameraModelFromName(model_name);
    } catch (const Error& e) {
      reader.Fail(e.what());
    }
    camera.width = ReadValue<int>(s, reader, "WIDTH");
    camera.height = ReadValue<int>(s, reader, "HEIGHT");
    const int n = CameraModelNumParams(camera.model);
    for (int i = 0; i < n; ++i) camera.params.push_back(ReadValue<double>(s, reader, "PARAMS"));
    ExpectEnd(s, reader);
    try {
      camera.Check();
    } catch (const Error& e) {
      reader.Fail(e.what());
    }
    if (!model->cameras.emplace(camera.camera_id, camera).second) {
      reader.Fail(StrCat("camera ", camera.camera_id, " appears twice"));
    }
  }
}

void ReadImagesText(std::istream& in, SparseModel* model, const std::string& source) {
  LineReader reader(in, source);
  std::string line;
  while (reader.Next(&line)) {
    auto s = reader.Stream(line);
    Image image;
    image.image_id = ReadValue<int>(s, reader, "IMAGE_ID");
    double q[4], t[3];
    for (double& v : q) v = ReadValue<double>(s, reader, "QW QX QY QZ");
    for (double& v : t) v = ReadValue<double>(s, reader, "TX TY TZ");
    image.camera_id = ReadValue<int>(s, reader, "CAMERA_ID");
    // The name may contain spaces: it is the rest of the line.
    std::string name;
    std::getline(s >> std::ws, name);
    if (name.empty()) reader.Fail("expected NAME");
    image.name = name;
    const double qnorm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (std::abs(qnorm - 1) > 1e-3) reader.Fail("the rotation quaternion is not of unit length");
    image.cam_from_world.rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
    image.cam_from_world.translation = Eigen::Vector3d(t[0], t[1], t[2]);

    const std::string points_line = reader.NextRequired("the POINTS2D line of an image");
    auto ps = reader.Stream(points_line);
    double x, y;
    while (ps >> x) {
      int64_t id;
      if (!(ps >> y >> id)) reader.Fail("POINTS2D must be triples X Y POINT3D_ID");
      Point2D p;
      p.xy = Eigen::Vector2d(x, y);
      p.point3D_id = id;
      image.points2D.push_back(p);
    }
    if (!ps.eof()) reader.Fail("POINTS2D holds a value that is not a number");
    if (!model->images.emplace(image.image_id, image).second) {
      reader.Fail(StrCat("image ", image.image_id, " appears twice"));
    }
  }
}

void ReadPoints3DText(std::istream& in, SparseModel* model, const std::string& source) {
  LineReader reader(in, source);
  std::string line;
  while (reader.Next(&line)) {
    auto s = reader.Stream(line);
    Point3D p;
    p.point3D_id = ReadValue<int64_t>(s, reader, "POINT3D_ID");
    for (int i = 0; i < 3; ++i) p.xyz[i] = ReadValue<double>(s, reader, "X Y Z");
    for (int i = 0; i < 3; ++i) {
      const int c = ReadValue<int>(s, reader, "R G B");
      if (c < 0 || c > 255) reader.Fail("a colour value is outside 0-255");
      p.color[i] = static_cast<uint8_t>(c);
    }
    p.error = ReadValue<double>(s, reader, "ERROR");
    int image_id;
    while (s >> image_id) {
      TrackElement e;
      e.image_id = image_id;
      if (!(s >> e.point2D_idx)) reader.Fail("TRACK must be pairs IMAGE_ID POINT2D_IDX");
      p.track.push_back(e);
    }
    if (!s.eof()) reader.Fail("TRACK holds a value that is not a number");
    if (!model->points3D.emplace(p.point3D_id, p).second) {
      reader.Fail(StrCat("point ", p.point3D_id, " appears twice"));
    }
  }
}

void WriteCamerasText(const SparseModel& model, std::ostream& out) {
  SetupOut(out);
  out << "# Camera list with one line of data per camera:\n"
      << "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
      << "# Number of cameras: " << model.cameras.size() << "\n";
  for (const auto& [id, camera] : model.cameras) {
    out << id << " " << CameraModelName(camera.model) << " " << camera.width << " "
        << camera.height;
    for (double p : camera.params) out << " " << p;
    out << "\n";
  }
}

void WriteImagesText(const SparseModel& model, std::ostream& out) {
  SetupOut(out);
  out << "# Image list with two lines of data per image:\n"
      << "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
      << "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
      << "# Number of images: " << model.images.size() << "\n";
  for (const auto& [id, image] : model.images) {
    const auto& q = image.cam_from_world.rotation;
    const auto& t = image.cam_from_world.translation;
    out << id << " " << q.w() << " " << q.x() << " " << q.y() << " " << q.z() << " " << t.x()
        << " " << t.y() << " " << t.z() << " " << image.camera_id << " " << image.name << "\n";
    bool first = true;
    for (const auto& p : image.points2D) {
      out << (first ? "" : " ") << p.xy.x() << " " << p.xy.y() << " " << p.point3D_id;
      first = false;
    }
    out << "\n";
  }
}

void WritePoints3DText(const SparseModel& model, std::ostream& out) {
  SetupOut(out);
  out << "# 3D point list with one line of data per point:\n"
      << "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
      << "# Number of points: " << model.points3D.size() << "\n";
  for (const auto& [id, p] : model.points3D) {
    out << id << " " << p.xyz.x() << " " << p.xyz.y() << " " << p.xyz.z() << " "
        << int(p.color[0]) << " " << int(p.color[1]) << " " << int(p.color[2]) << " " << p.error;
    for (const auto& e : p.track) out << " " << e.image_id << " " << e.point2D_idx;
    out << "\n";
  }
}

SparseModel ReadSparseModelText(const std::string& dir) {
  SparseModel model;
  const auto read = [&](const char* name, auto reader) {
    const std::string path = JoinPath(dir, name);
    std::ifstream in(path);
    if (!in) {
      ThrowError("Cannot open '", path,
                 "': a COLMAP text model needs cameras.txt, images.txt and points3D.txt.");
    }
    reader(in, &model, path);
  };
  read("cameras.txt", ReadCamerasText);
  read("images.txt", ReadImagesText);
  const std::string points = JoinPath(dir, "points3D.txt");
  if (FileExists(points)) read("points3D.txt", ReadPoints3DText);
  model.Check();
  return model;
}

void WriteSparseModelText(const SparseModel& model, const std::string& dir) {
  CreateDirs(dir);
  WriteStreamAtomic(JoinPath(dir, "cameras.txt"),
                    [&](std::ostream& out) { WriteCamerasText(model, out); });
  WriteStreamAtomic(JoinPath(dir, "images.txt"),
                    [&](std::ostream& out) { WriteImagesText(model, out); });
  WriteStreamAtomic(JoinPath(dir, "points3D.txt"),
                    [&](std::ostream& out) { WritePoints3DText(model, out); });
}

}  // namespace facemvs
