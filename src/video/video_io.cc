#include "facemvs/video/video_io.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/videoio.hpp>

#include "facemvs/core/error.h"
#include "facemvs/core/file_util.h"

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/display.h>
#include <libavutil/imgutils.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
}

namespace facemvs {

bool IsVideoPath(const std::string& path) {
  const std::string ext = FileExtensionLower(path);
  for (const char* e : {".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm"}) {
    if (ext == e) return true;
  }
  return false;
}

struct VideoReader::Impl {
  cv::VideoCapture capture;
  cv::Mat first;  // read at opening, returned by the first Read()
  double first_time_s = 0;
};

VideoReader::VideoReader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  if (!FileExists(path)) ThrowError("The video '", path, "' does not exist.");
  std::error_code ec;
  if (std::filesystem::file_size(path, ec) == 0) {
    ThrowError("The video '", path, "' is empty; record or copy it again.");
  }
  // Failures are reported here, in one sentence, not in FFmpeg's words.
  setenv("OPENCV_FFMPEG_LOGLEVEL", "-8", 0);
  av_log_set_level(AV_LOG_QUIET);
  cv::VideoCapture& cap = impl_->capture;
  if (!cap.open(path, cv::CAP_FFMPEG) || !cap.isOpened()) {
    ThrowError("The video '", path,
               "' cannot be decoded (broken, truncated or not a video); check that it plays, "
               "or record it again.");
  }
  cap.set(cv::CAP_PROP_ORIENTATION_AUTO, 1);
  info_.fps = cap.get(cv::CAP_PROP_FPS);
  info_.frames = static_cast<int64_t>(cap.get(cv::CAP_PROP_FRAME_COUNT));
  info_.rotation_deg =
      (static_cast<int>(std::lround(cap.get(cv::CAP_PROP_ORIENTATION_META))) % 360 + 360) % 360;
  const int fourcc = static_cast<int>(cap.get(cv::CAP_PROP_FOURCC));
  for (int i = 0; i < 4; ++i) {
    const char ch = static_cast<char>((fourcc >> (8 * i)) & 0xff);
    if (ch > ' ') info_.codec += ch;
  }
  // The first frame tells the upright size (back-ends differ in what they report before).
  if (!cap.read(impl_->first) || impl_->first.empty()) {
    ThrowError("The video '", path,
               "' has no frame that decodes; check that it plays, or record it again.");
  }
  impl_->first_time_s = cap.get(cv::CAP_PROP_POS_MSEC) / 1000.0;
  info_.width = impl_->first.cols;
  info_.height = impl_->first.rows;
  if (!(info_.fps > 0 && info_.fps < 1000)) info_.fps = 30;
  info_.seconds = info_.frames > 0 ? info_.frames / info_.fps : 0;
}

VideoReader::~VideoReader() = default;

bool VideoReader::Read(cv::Mat* bgr, double* time_s) {
  cv::Mat frame;
  double t = 0;
  if (read_ == 0) {
    frame = impl_->first;
    impl_->first.release();
    t = impl_->first_time_s;
  } else {
    if (!impl_->capture.read(frame) || frame.empty()) return false;
    t = impl_->capture.get(cv::CAP_PROP_POS_MSEC) / 1000.0;
  }
  if (frame.cols != info_.width || frame.rows != info_.height) return false;  // a broken tail
  if (time_s) *time_s = t > 0 || read_ == 0 ? t : read_ / info_.fps;
  *bgr = frame;
  ++read_;
  return true;
}

void VideoWriterOptions::Check() const {
  if (!(fps > 0 && fps <= 240))
    ThrowError("The video frame rate must be in (0, 240], not ", fps, ".");
  if (!(bitrate_mbps > 0.05 && bitrate_mbps <= 200)) {
    ThrowError("The video bitrate must be in (0.05, 200] Mbit/s, not ", bitrate_mbps, ".");
  }
  if (keyframe_interval < 1) ThrowError("The keyframe interval must be at least 1.");
  if (rotation_deg % 90 != 0 || rotation_deg < 0 || rotation_deg >= 360) {
    ThrowError("The video rotation must be 0, 90, 180 or 270 degrees, not ", rotation_deg, ".");
  }
}

namespace {

std::string AvError(int code) {
  char text[AV_ERROR_MAX_STRING_SIZE] = {0};
  av_strerror(code, text, sizeof(text));
  return text;
}

}  // namespace

struct VideoWriter::Impl {
  std::string path, temp_path;
  VideoWriterOptions options;
  int width = 0, height = 0;       // upright
  int stored_w = 0, stored_h = 0;  // in the file
  AVFormatContext* format = nullptr;
  AVCodecContext* codec = nullptr;
  AVStream* stream = nullptr;
  AVFrame* frame = nullptr;
  AVPacket* packet = nullptr;
  SwsContext* sws = nullptr;
  int64_t next_pts = 0;
  bool closed = false;

  void Drain(bool flush) {
    if (flush) avcodec_send_frame(codec, nullptr);
    while (true) {
      const int r = avcodec_receive_packet(codec, packet);
      if (r == AVERROR(EAGAIN) || r == AVERROR_EOF) break;
      if (r < 0) ThrowError("Encoding the video '", path, "' failed: ", AvError(r), ".");
      if (packet->duration == 0) packet->duration = 1;
      av_packet_rescale_ts(packet, codec->time_base, stream->time_base);
      packet->stream_index = stream->index;
      const int w = av_interleaved_write_frame(format, packet);
      if (w < 0) ThrowError("Writing the video '", path, "' failed: ", AvError(w), ".");
    }
  }

  void Free() {
    if (sws) sws_freeContext(sws), sws = nullptr;
    if (frame) av_frame_free(&frame);
    if (packet) av_packet_free(&packet);
    if (codec) avcodec_free_context(&codec);
    if (format) {
      if (format->pb) avio_closep(&format->pb);
      avformat_free_context(format);
      format = nullptr;
    }
  }
};

VideoWriter::VideoWriter(const std::string& path, int width, int height,
                         const VideoWriterOptions& options)
    : impl_(std::make_unique<Impl>()) {
  options.Check();
  if (width < 16 || height < 16 || width % 2 || height % 2) {
    ThrowError("Video frames must be at least 16x16 with even sides, not ", width, "x", height,
               ".");
  }
  Impl& m = *impl_;
  m.path = path;
  m.temp_path = StrCat(path, ".tmp.", getpid());
  m.options = options;
  m.width = width;
  m.height = height;
  const bool turned = options.rotation_deg == 90 || options.rotation_deg == 270;
  m.stored_w = turned ? height : width;
  m.stored_h = turned ? width : height;
  av_log_set_level(AV_LOG_ERROR);
  const AVCodec* encoder = avcodec_find_encoder_by_name("libx264");
  if (!encoder) encoder = avcodec_find_encoder(AV_CODEC_ID_H264);
  if (!encoder) ThrowError("FFmpeg has no H.264 encoder; install libavcodec59 (scripts/setup.sh).");
  if (avformat_alloc_output_context2(&m.format, nullptr, "mp4", m.temp_path.c_str()) < 0) {
    ThrowError("FFmpeg cannot write MP4 files here.");
  }
  m.stream = avformat_new_stream(m.format, nullptr);
  m.codec = avcodec_alloc_context3(encoder);
  const AVRational rate = av_d2q(options.fps, 100000);
  m.codec->width = m.stored_w;
  m.codec->height = m.stored_h;
  m.codec->time_base = av_inv_q(rate);
  m.codec->framerate = rate;
  m.codec->pix_fmt = AV_PIX_FMT_YUV420P;
  m.codec->bit_rate = static_cast<int64_t>(options.bitrate_mbps * 1e6);
  m.codec->rc_max_rate = 2 * m.codec->bit_rate;
  m.codec->rc_buffer_size = static_cast<int>(2 * m.codec->bit_rate);
  m.codec->gop_size = options.keyframe_interval;
  m.codec->max_b_frames = 2;
  m.codec->thread_count = 0;
  if (m.format->oformat->flags & AVFMT_GLOBALHEADER) m.codec->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
  av_opt_set(m.codec->priv_data, "preset", "veryfast", 0);
  int r = avcodec_open2(m.codec, encoder, nullptr);
  if (r < 0) ThrowError("The H.264 encoder did not open: ", AvError(r), ".");
  avcodec_parameters_from_context(m.stream->codecpar, m.codec);
  m.stream->time_base = m.codec->time_base;
  m.stream->avg_frame_rate = rate;
  if (options.rotation_deg != 0) {
    // The display matrix holds the counter-clockwise angle.
    auto* matrix = reinterpret_cast<int32_t*>(
        av_stream_new_side_data(m.stream, AV_PKT_DATA_DISPLAYMATRIX, 9 * sizeof(int32_t)));
    av_display_rotation_set(matrix, -options.rotation_deg);
  }
  r = avio_open(&m.format->pb, m.temp_path.c_str(), AVIO_FLAG_WRITE);
  if (r < 0) ThrowError("Cannot write the video '", path, "': ", AvError(r), ".");
  r = avformat_write_header(m.format, nullptr);
  if (r < 0) ThrowError("Writing the video '", path, "' failed: ", AvError(r), ".");
  m.frame = av_frame_alloc();
  m.frame->format = AV_PIX_FMT_YUV420P;
  m.frame->width = m.stored_w;
  m.frame->height = m.stored_h;
  av_frame_get_buffer(m.frame, 0);
  m.packet = av_packet_alloc();
  m.sws = sws_getContext(m.stored_w, m.stored_h, AV_PIX_FMT_BGR24, m.stored_w, m.stored_h,
                         AV_PIX_FMT_YUV420P, SWS_BICUBIC, nullptr, nullptr, nullptr);
}

VideoWriter::~VideoWriter() {
  impl_->Free();
  if (!impl_->closed) {
    std::error_code ec;
    std::filesystem::remove(impl_->temp_path, ec);
  }
}

void VideoWriter::Write(const cv::Mat& bgr) {
  Impl& m = *impl_;
  FACEMVS_CHECK(!m.closed && bgr.type() == CV_8UC3 && bgr.cols == m.width && bgr.rows == m.height);
  cv::Mat stored = bgr;
  // Stored turned back, so that the player's clockwise turn shows it upright.
  if (m.options.rotation_deg == 90) cv::rotate(bgr, stored, cv::ROTATE_90_COUNTERCLOCKWISE);
  if (m.options.rotation_deg == 180) cv::rotate(bgr, stored, cv::ROTATE_180);
  if (m.options.rotation_deg == 270) cv::rotate(bgr, stored, cv::ROTATE_90_CLOCKWISE);
  if (!stored.isContinuous()) stored = stored.clone();
  av_frame_make_writable(m.frame);
  const uint8_t* src[1] = {stored.data};
  const int stride[1] = {static_cast<int>(stored.step)};
  sws_scale(m.sws, src, stride, 0, m.stored_h, m.frame->data, m.frame->linesize);
  m.frame->pts = m.next_pts++;
  const int r = avcodec_send_frame(m.codec, m.frame);
  if (r < 0) ThrowError("Encoding the video '", m.path, "' failed: ", AvError(r), ".");
  m.Drain(false);
}

void VideoWriter::Close() {
  Impl& m = *impl_;
  if (m.closed) return;
  m.Drain(true);
  const int r = av_write_trailer(m.format);
  if (r < 0) ThrowError("Writing the video '", m.path, "' failed: ", AvError(r), ".");
  m.Free();
  std::error_code ec;
  std::filesystem::rename(m.temp_path, m.path, ec);
  if (ec) ThrowError("Cannot write the video '", m.path, "': ", ec.message(), ".");
  m.closed = true;
}

}  // namespace facemvs
