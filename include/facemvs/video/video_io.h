// Videos at the edges: frames decoded with OpenCV's video I/O (FFmpeg back-end, rotation
// metadata applied so that portrait phone videos come out upright), and H.264 written with
// FFmpeg's libavcodec (libx264) at a chosen bitrate, as a phone would, for synthetic captures.
#pragma once

#include <cstdint>
#include <memory>
#include <opencv2/core/mat.hpp>
#include <string>

namespace facemvs {

// True for the containers phones and cameras write (.mp4 .mov .m4v .avi .mkv .webm).
bool IsVideoPath(const std::string& path);

struct VideoInfo {
  int width = 0, height = 0;  // of the upright frames
  double fps = 0;
  int64_t frames = 0;  // the container's count (decoding may find fewer)
  double seconds = 0;
  int rotation_deg = 0;  // clockwise turn the metadata asks for (applied)
  std::string codec;     // FourCC
};

// Decodes frames in order. Construction throws one sentence for a missing, unreadable or
// frameless file.
class VideoReader {
 public:
  explicit VideoReader(const std::string& path);
  ~VideoReader();
  const VideoInfo& Info() const { return info_; }
  // The next frame (upright, BGR) and its presentation time in seconds; false at the end.
  bool Read(cv::Mat* bgr, double* time_s = nullptr);
  int64_t FramesRead() const { return read_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  VideoInfo info_;
  int64_t read_ = 0;
};

struct VideoWriterOptions {
  double fps = 30;
  // Phones record 1080p at 30 fps at 12-17 Mbit/s.
  double bitrate_mbps = 12;
  int keyframe_interval = 30;
  // Clockwise turn a player applies for display (90 for a portrait phone video): the frames
  // given upright are stored turned the other way, with the display matrix saying so.
  int rotation_deg = 0;
  void Check() const;
};

// H.264 in MP4. Written beside the target and renamed by Close(): a writer destroyed without
// Close() leaves no file.
class VideoWriter {
 public:
  // width x height of the upright frames given to Write().
  VideoWriter(const std::string& path, int width, int height, const VideoWriterOptions& options);
  ~VideoWriter();
  void Write(const cv::Mat& bgr);
  void Close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace facemvs
