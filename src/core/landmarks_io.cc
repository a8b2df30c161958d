#include "facemvs/core/landmarks_io.h"

#include <fstream>
#include <locale>
#include <sstream>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {

void WriteLandmarks(const Landmarks2D& points, const std::string& path) {
  WriteStreamAtomic(path, [&](std::ostream& out) {
    out.precision(10);
    for (const auto& p : points) out << p.x() << " " << p.y() << "\n";
  });
}

Landmarks2D ReadLandmarks(const std::string& path) {
  std::ifstream in(path);
  if (!in) ThrowError("Cannot open landmarks '", path, "'.");
  in.imbue(std::locale::classic());
  Landmarks2D points;
  for (int i = 0; i < kNumLandmarks; ++i) {
    if (!(in >> points[i].x() >> points[i].y()) || !points[i].allFinite()) {
      ThrowError("Landmarks '", path, "' line ", i + 1, " is not 'x y'; it needs 68 rows.");
    }
  }
  return points;
}

void WriteLandmarks3D(const std::vector<Landmark3D>& landmarks, const SparseModel& model,
                      const std::string& path) {
  WriteStreamAtomic(path, [&](std::ostream& out) {
    out.precision(10);
    out << "# id x y z views rms_px [image names]\n";
    for (const Landmark3D& l : landmarks) {
      out << l.id << " " << l.point.x() << " " << l.point.y() << " " << l.point.z() << " "
          << l.image_ids.size() << " " << l.rms_px;
      for (int id : l.image_ids) out << " " << model.images.at(id).name;
      out << "\n";
    }
  });
}

std::vector<Landmark3D> ReadLandmarks3D(const std::string& path) {
  std::ifstream in(path);
  if (!in) ThrowError("Cannot open 3D landmarks '", path, "'; run 'facemvs landmarks' first.");
  std::vector<Landmark3D> out;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream s(line);
    s.imbue(std::locale::classic());
    Landmark3D l;
    size_t views = 0;
    if (!(s >> l.id >> l.point.x() >> l.point.y() >> l.point.z() >> views >> l.rms_px) ||
        l.id < 0 || l.id >= kNumLandmarks || !l.point.allFinite()) {
      ThrowError("3D landmarks '", path, "' line ", number, " is malformed (id 0-67 x y z views rms).");
    }
    out.push_back(l);
  }
  return out;
}

}  // namespace facemvs
