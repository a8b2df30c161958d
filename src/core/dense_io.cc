#include "facemvs/core/dense_io.h"

#include <algorithm>
#include <fstream>
#include <locale>
#include <vector>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

namespace facemvs {

cv::Mat ReadDenseMap(std::istream& in, const std::string& source) {
  in.imbue(std::locale::classic());
  int width = 0, height = 0, channels = 0;
  char s1 = 0, s2 = 0, s3 = 0;
  if (!(in >> width >> s1 >> height >> s2 >> channels >> s3) || s1 != '&' || s2 != '&' ||
      s3 != '&') {
    ThrowError("'", source, "' is not a COLMAP dense map (header 'W&H&C&' expected).");
  }
  if (width <= 0 || height <= 0 || (channels != 1 && channels != 3) ||
      static_cast<int64_t>(width) * height > (int64_t{1} << 28)) {
    ThrowError("'", source, "' has an invalid size ", width, "x", height, "x", channels, ".");
  }
  const size_t n = static_cast<size_t>(width) * height * channels;
  // In chunks, so that a header announcing more than the file holds costs only what is there
  // (the fuzzer's 40-byte files announced up to 3 GB, zeroed before the read failed: 67 runs/s).
  std::vector<float> data;
  constexpr size_t kChunk = size_t{1} << 20;
  while (data.size() < n) {
    const size_t have = data.size(), take = std::min(kChunk, n - have);
    data.resize(have + take);
    if (!in.read(reinterpret_cast<char*>(data.data() + have),
                 static_cast<std::streamsize>(take * sizeof(float)))) {
      ThrowError("'", source, "' is truncated: the header announces ", width, "x", height, "x",
                 channels, " values.");
    }
  }
  cv::Mat map(height, width, CV_32FC(channels));
  for (int c = 0; c < channels; ++c) {
    for (int y = 0; y < height; ++y) {
      float* row = map.ptr<float>(y);
      for (int x = 0; x < width; ++x) {
        row[x * channels + c] = data[(static_cast<size_t>(c) * height + y) * width + x];
      }
    }
  }
  return map;
}

cv::Mat ReadDenseMapFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) ThrowError("Cannot open dense map '", path, "'.");
  return ReadDenseMap(in, path);
}

void WriteDenseMap(const cv::Mat& map, std::ostream& out) {
  FACEMVS_CHECK(map.depth() == CV_32F);
  const int channels = map.channels();
  out << map.cols << "&" << map.rows << "&" << channels << "&";
  std::vector<float> data(static_cast<size_t>(map.total()) * channels);
  for (int c = 0; c < channels; ++c) {
    for (int y = 0; y < map.rows; ++y) {
      const float* row = map.ptr<float>(y);
      for (int x = 0; x < map.cols; ++x) {
        data[(static_cast<size_t>(c) * map.rows + y) * map.cols + x] = row[x * channels + c];
      }
    }
  }
  out.write(reinterpret_cast<const char*>(data.data()),
            static_cast<std::streamsize>(data.size() * 4));
}

void WriteDenseMapFile(const cv::Mat& map, const std::string& path) {
  WriteStreamAtomic(path, [&](std::ostream& out) { WriteDenseMap(map, out); }, true);
}

void ConsistencyGraph::Add(int col, int row, const std::vector<int32_t>& images) {
  if (images.empty()) return;
  data.push_back(col);
  data.push_back(row);
  data.push_back(static_cast<int32_t>(images.size()));
  data.insert(data.end(), images.begin(), images.end());
}

void WriteConsistencyGraphFile(const ConsistencyGraph& graph, const std::string& path) {
  FACEMVS_CHECK(graph.width > 0 && graph.height > 0);
  WriteStreamAtomic(path, [&](std::ostream& out) {
    out << graph.width << "&" << graph.height << "&1&";
    out.write(reinterpret_cast<const char*>(graph.data.data()),
              static_cast<std::streamsize>(graph.data.size() * sizeof(int32_t)));
  }, true);
}

PointVisibility ReadVisibility(std::istream& in, const std::string& source) {
  uint64_t count = 0;
  in.read(reinterpret_cast<char*>(&count), sizeof(count));
  if (!in) ThrowError("Visibility file '", source, "' is empty or truncated.");
  PointVisibility out;
  for (uint64_t i = 0; i < count; ++i) {
    uint32_t n = 0;
    in.read(reinterpret_cast<char*>(&n), sizeof(n));
    if (!in || n > (1u << 20)) {
      ThrowError("Visibility file '", source, "' is truncated or corrupt at point ", i, ".");
    }
    std::vector<uint32_t> views(n);
    in.read(reinterpret_cast<char*>(views.data()), static_cast<std::streamsize>(n * sizeof(uint32_t)));
    if (!in) ThrowError("Visibility file '", source, "' is truncated at point ", i, ".");
    out.push_back(std::move(views));
  }
  return out;
}

PointVisibility ReadVisibilityFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) ThrowError("Cannot open visibility file '", path, "'.");
  return ReadVisibility(in, path);
}

void WriteVisibility(const PointVisibility& visibility, std::ostream& out) {
  const uint64_t count = visibility.size();
  out.write(reinterpret_cast<const char*>(&count), sizeof(count));
  for (const auto& views : visibility) {
    const uint32_t n = static_cast<uint32_t>(views.size());
    out.write(reinterpret_cast<const char*>(&n), sizeof(n));
    out.write(reinterpret_cast<const char*>(views.data()),
              static_cast<std::streamsize>(n * sizeof(uint32_t)));
  }
}

void WriteVisibilityFile(const PointVisibility& visibility, const std::string& path) {
  WriteStreamAtomic(path, [&](std::ostream& out) { WriteVisibility(visibility, out); }, true);
}

}  // namespace facemvs
