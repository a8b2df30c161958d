#include "facemvs/sfm/triangulate.h"

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/flann.hpp>
#include <opencv2/imgproc.hpp>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"
#include "facemvs/core/image_io.h"
#include "facemvs/core/logging.h"
#include "facemvs/core/progress.h"
#include "matching.h"
#include "union_find.h"

namespace facemvs {
namespace {

struct Features {
  std::vector<Eigen::Vector2d> pixels;      // COLMAP convention (pixel centres at +0.5)
  std::vector<float> responses;
  std::vector<Eigen::Vector2d> normalized;  // undistorted normalized coordinates
  cv::Mat descriptors;
  std::vector<std::array<uint8_t, 3>> colors;
};

Features Detect(const std::string& path, const Camera& camera, const KnownPoseTriangulationOptions& o) {
  const cv::Mat color = ReadImage(path);
  if (color.cols != camera.width || color.rows != camera.height) {
    ThrowError("Photo '", path, "' is ", color.cols, "x", color.rows, " but its camera is ",
               camera.width, "x", camera.height, ".");
  }
  cv::Mat gray;
  cv::cvtColor(color, gray, cv::COLOR_BGR2GRAY);
  const double scale = std::min(1.0, static_cast<double>(o.max_image_size) /
                                         std::max(gray.cols, gray.rows));
  cv::Mat small = gray;
  if (scale < 1) cv::resize(gray, small, cv::Size(), scale, scale, cv::INTER_AREA);
  auto sift = cv::SIFT::create(o.max_features, 3, o.sift_contrast);
  std::vector<cv::KeyPoint> keypoints;
  Features f;
  sift->detectAndCompute(small, cv::noArray(), keypoints, f.descriptors);
  for (const cv::KeyPoint& k : keypoints) {
    const Eigen::Vector2d pixel((k.pt.x + 0.5) / scale, (k.pt.y + 0.5) / scale);
    f.pixels.push_back(pixel);
    f.responses.push_back(k.response);
    f.normalized.push_back(camera.CamFromImg(pixel));
    const int x = std::clamp(static_cast<int>(pixel.x()), 0, color.cols - 1);
    const int y = std::clamp(static_cast<int>(pixel.y()), 0, color.rows - 1);
    const cv::Vec3b c = color.at<cv::Vec3b>(y, x);
    f.colors.push_back({c[2], c[1], c[0]});
  }
  return f;
}

std::vector<std::pair<int, int>> Match(const Features& a, const Features& b, double ratio) {
  return sfm_internal::MutualRatioMatches(a.descriptors, b.descriptors, ratio);
}

double AngleDeg(const Eigen::Vector3d& point, const Eigen::Vector3d& c1, const Eigen::Vector3d& c2) {
  const Eigen::Vector3d a = (c1 - point).normalized(), b = (c2 - point).normalized();
  return std::acos(std::clamp(a.dot(b), -1.0, 1.0)) * 180 / M_PI;
}

}  // namespace

void KnownPoseTriangulationOptions::Check() const {
  if (max_image_size < 64 || max_features < 10 || neighbours < 1) {
    ThrowError("Triangulation needs images of 64 px or more, 10 features and 1 neighbour.");
  }
  if (!(ratio > 0 && ratio <= 1) || !(epipolar_px > 0) || !(max_reprojection_px > 0) ||
      !(min_angle_deg >= 0) || !(max_pair_angle_deg > 0) || appearance_pairs < 0 ||
      appearance_features < 10 || min_overlap_inliers < 8) {
    ThrowError("Triangulation tolerances must be positive (ratio at most 1).");
  }
}

KnownPoseTriangulationSummary TriangulateKnownPoses(const std::string& images_dir,
                                                    const KnownPoseTriangulationOptions& o,
                                                    SparseModel* model) {
  o.Check();
  const auto start = std::chrono::steady_clock::now();
  std::vector<int> ids;
  for (const auto& [id, image] : model->images) ids.push_back(id);
  const int n = static_cast<int>(ids.size());
  if (n < 2) ThrowError("Triangulation needs at least two posed photos.");
  for (int id : ids) {
    const std::string path = JoinPath(images_dir, model->images.at(id).name);
    if (!FileExists(path)) {
      ThrowError("Photo '", path, "' of the camera model is missing; put it there or pass the ",
                 "folder that holds the photos.");
    }
  }
  std::vector<Features> features(n);
  {
    Progress progress("triangulate: features", n);
    cv::parallel_for_(cv::Range(0, n), [&](const cv::Range& r) {
      for (int i = r.start; i < r.end; ++i) {
        const Image& image = model->images.at(ids[i]);
        features[i] = Detect(JoinPath(images_dir, image.name), model->CameraOf(image), o);
        progress.Tick();
      }
    });
    progress.Finish();
  }
  // Pairs: each view with its nearest views by viewing direction, and with the views it
  // resembles most (the strongest few features of every pair of views, matched).
  std::vector<std::pair<int, int>> pairs;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d di = model->images.at(ids[i]).ViewingDirection();
    std::vector<std::pair<double, int>> near;
    for (int j = 0; j < n; ++j) {
      if (j == i) continue;
      const double angle =
          std::acos(std::clamp(di.dot(model->images.at(ids[j]).ViewingDirection()), -1.0, 1.0)) *
          180 / M_PI;
      if (angle <= o.max_pair_angle_deg) near.emplace_back(angle, j);
    }
    std::sort(near.begin(), near.end());
    for (int k = 0; k < std::min<int>(o.neighbours, near.size()); ++k) {
      pairs.emplace_back(std::min(i, near[k].second), std::max(i, near[k].second));
    }
  }
  if (o.appearance_pairs > 0) {
    std::vector<Features> strongest(n);
    for (int i = 0; i < n; ++i) {
      std::vector<int> order(features[i].pixels.size());
      std::iota(order.begin(), order.end(), 0);
      std::sort(order.begin(), order.end(), [&](int a, int b) {
        return features[i].responses[a] > features[i].responses[b];
      });
      order.resize(std::min<size_t>(order.size(), o.appearance_features));
      for (int q : order) strongest[i].descriptors.push_back(features[i].descriptors.row(q));
    }
    std::vector<std::vector<int>> score(n, std::vector<int>(n, 0));
    cv::parallel_for_(cv::Range(0, n), [&](const cv::Range& r) {
      for (int i = r.start; i < r.end; ++i) {
        for (int j = i + 1; j < n; ++j) {
          score[i][j] = static_cast<int>(Match(strongest[i], strongest[j], o.ratio).size());
        }
      }
    });
    for (int i = 0; i < n; ++i) {
      std::vector<std::pair<int, int>> ranked;
      for (int j = 0; j < n; ++j) {
        if (j != i) ranked.emplace_back(-score[std::min(i, j)][std::max(i, j)], j);
      }
      std::sort(ranked.begin(), ranked.end());
      for (int k = 0; k < std::min<int>(o.appearance_pairs, ranked.size()); ++k) {
        pairs.emplace_back(std::min(i, ranked[k].second), std::max(i, ranked[k].second));
      }
    }
  }
  std::sort(pairs.begin(), pairs.end());
  pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());

  // Matches kept where they lie within epipolar_px of the known epipolar lines; a fundamental
  // matrix fitted to the matches alone tells whether the photos overlap at all.
  std::vector<std::vector<std::pair<int, int>>> verified(pairs.size());
  std::vector<int> overlap(pairs.size(), 0);
  {
    Progress progress("triangulate: matching", pairs.size());
    cv::parallel_for_(cv::Range(0, static_cast<int>(pairs.size())), [&](const cv::Range& r) {
      for (int p = r.start; p < r.end; ++p) {
        const auto [i, j] = pairs[p];
        const Image& a = model->images.at(ids[i]);
        const Image& b = model->images.at(ids[j]);
        const Rigid3d b_from_a = b.cam_from_world * a.cam_from_world.Inverse();
        Eigen::Matrix3d tx;
        const Eigen::Vector3d& t = b_from_a.translation;
        tx << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
        const Eigen::Matrix3d e = tx * b_from_a.rotation.toRotationMatrix();
        const double fa = model->CameraOf(a).CalibrationMatrix()(0, 0);
        const double fb = model->CameraOf(b).CalibrationMatrix()(0, 0);
        const std::vector<std::pair<int, int>> matches = Match(features[i], features[j], o.ratio);
        if (matches.size() >= 8) {
          std::vector<cv::Point2f> pa, pb;
          for (const auto& [qa, qb] : matches) {
            pa.emplace_back(static_cast<float>(features[i].pixels[qa].x()),
                            static_cast<float>(features[i].pixels[qa].y()));
            pb.emplace_back(static_cast<float>(features[j].pixels[qb].x()),
                            static_cast<float>(features[j].pixels[qb].y()));
          }
          cv::Mat inliers;
          cv::findFundamentalMat(pa, pb, cv::FM_RANSAC, 2 * o.epipolar_px, 0.999, inliers);
          overlap[p] = inliers.empty() ? 0 : cv::countNonZero(inliers);
        }
        for (const auto& [qa, qb] : matches) {
          const Eigen::Vector3d xa = features[i].normalized[qa].homogeneous();
          const Eigen::Vector3d xb = features[j].normalized[qb].homogeneous();
          const Eigen::Vector3d line_b = e * xa, line_a = e.transpose() * xb;
          const double residual = std::abs(xb.dot(line_b));
          const double db = fb * residual / line_b.head<2>().norm();
          const double da = fa * residual / line_a.head<2>().norm();
          if (db <= o.epipolar_px && da <= o.epipolar_px) verified[p].emplace_back(qa, qb);
        }
        progress.Tick();
      }
    });
    progress.Finish();
  }

  // The largest group of views joined by overlapping pairs whose poses agree is the model's
  // frame; a view outside it overlaps some of them but its pose says otherwise.
  KnownPoseTriangulationSummary summary;
  std::vector<char> trusted(n, 1);
  {
    sfm_internal::UnionFind group(n);
    std::vector<char> disputed(n, 0);
    for (size_t p = 0; p < pairs.size(); ++p) {
      if (overlap[p] < o.min_overlap_inliers) continue;
      const bool agree = 2 * static_cast<int>(verified[p].size()) >= overlap[p];
      if (agree) {
        group.Join(pairs[p].first, pairs[p].second);
      } else {
        disputed[pairs[p].first] = disputed[pairs[p].second] = 1;
      }
    }
    // A group outside the main one is left out when one of its views is disputed: a group
    // that merely sees what nobody else sees has nothing against it.
    std::vector<int> size(n, 0);
    std::vector<char> group_disputed(n, 0);
    for (int i = 0; i < n; ++i) {
      ++size[group.Find(i)];
      if (disputed[i]) group_disputed[group.Find(i)] = 1;
    }
    const int main_group = static_cast<int>(std::max_element(size.begin(), size.end()) - size.begin());
    for (int i = 0; i < n; ++i) {
      if (group.Find(i) != main_group && group_disputed[group.Find(i)]) {
        trusted[i] = 0;
        summary.inconsistent.push_back(model->images.at(ids[i]).name);
      }
    }
    if (!summary.inconsistent.empty()) {
      LogWarning("triangulate: the cameras of ", summary.inconsistent.size(), " views (",
                 summary.inconsistent.front(), summary.inconsistent.size() > 1 ? ", ..." : "",
                 ") disagree with what the photos show: they overlap other views, but not where ",
                 "their poses put them");
    }
    for (size_t p = 0; p < pairs.size(); ++p) {
      if (!trusted[pairs[p].first] || !trusted[pairs[p].second]) verified[p].clear();
    }
  }

  // Tracks over all pairs; a track that sees a view twice is ambiguous and dropped.
  std::vector<int> offset(n + 1, 0);
  for (int i = 0; i < n; ++i) offset[i + 1] = offset[i] + static_cast<int>(features[i].pixels.size());
  sfm_internal::UnionFind tracks(offset[n]);  // over (view, feature) nodes
  summary.pairs = static_cast<int>(pairs.size());
  for (size_t p = 0; p < pairs.size(); ++p) {
    summary.matches += static_cast<int64_t>(verified[p].size());
    for (const auto& [qa, qb] : verified[p]) {
      tracks.Join(offset[pairs[p].first] + qa, offset[pairs[p].second] + qb);
    }
  }
  std::map<int, std::vector<std::pair<int, int>>> members;  // root -> (view, feature)
  for (int i = 0; i < n; ++i) {
    for (int q = 0; q < static_cast<int>(features[i].pixels.size()); ++q) {
      members[tracks.Find(offset[i] + q)].emplace_back(i, q);
    }
  }
  model->points3D.clear();
  for (auto& [id, image] : model->images) image.points2D.clear();
  int64_t next_id = 1;
  for (auto& [root, list] : members) {
    if (list.size() < 2) continue;  // a feature matched with nothing
    bool repeated = false;
    for (size_t k = 1; k < list.size(); ++k) repeated |= list[k].first == list[k - 1].first;
    if (repeated || list.size() < 2) continue;
    // The widest pair of observations gives the point; the others must agree with it.
    double best_angle = -1;
    Eigen::Vector3d point = Eigen::Vector3d::Zero();
    for (size_t a = 0; a < list.size() && a < 8; ++a) {
      for (size_t b = a + 1; b < list.size() && b < 8; ++b) {
        const Image& ia = model->images.at(ids[list[a].first]);
        const Image& ib = model->images.at(ids[list[b].first]);
        Eigen::Vector3d x;
        if (!TriangulatePoint(ia.cam_from_world, features[list[a].first].normalized[list[a].second],
                              ib.cam_from_world, features[list[b].first].normalized[list[b].second],
                              &x)) {
          continue;
        }
        const double angle = AngleDeg(x, ia.ProjectionCenter(), ib.ProjectionCenter());
        if (angle > best_angle) best_angle = angle, point = x;
      }
    }
    if (best_angle < o.min_angle_deg) continue;
    std::vector<std::pair<int, int>> agree;
    double error_sum = 0;
    for (const auto& [v, q] : list) {
      const Image& image = model->images.at(ids[v]);
      const Eigen::Vector3d pc = image.cam_from_world * point;
      if (pc.z() <= 0) continue;
      const double e = (model->CameraOf(image).Project(pc) - features[v].pixels[q]).norm();
      if (e > o.max_reprojection_px) continue;
      agree.emplace_back(v, q);
      error_sum += e;
    }
    if (agree.size() < 2) continue;
    Point3D p3;
    p3.point3D_id = next_id++;
    p3.xyz = point;
    p3.error = error_sum / agree.size();
    p3.color = features[agree[0].first].colors[agree[0].second];
    for (const auto& [v, q] : agree) {
      Image& image = model->images.at(ids[v]);
      p3.track.push_back({ids[v], static_cast<int>(image.points2D.size())});
      image.points2D.push_back({features[v].pixels[q], p3.point3D_id});
    }
    model->points3D[p3.point3D_id] = std::move(p3);
  }
  summary.points = static_cast<int64_t>(model->points3D.size());
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  LogInfo("triangulate: ", summary.points, " points from ", summary.matches, " matches over ",
          summary.pairs, " view pairs in ", std::lround(summary.seconds), " s");
  return summary;
}

}  // namespace facemvs
