#pragma once
// Rollout videos (MP4: H.264 where OpenCV's FFmpeg has an encoder, else mp4v) and single pictures (PNG) from env Images.
#include <memory>
#include <string>
#include <vector>

#include "envs/env.h"

namespace qwm::envs {

class VideoWriter {
 public:
  // Opens `path` (.mp4) for frames of width x height RGB at `fps`. Throws std::runtime_error
  // naming the path if the file cannot be opened (missing folder, no write permission, no
  // encoder in this OpenCV build). H.264 (avc1) when the sizes are even and the encoder is there,
  // else mp4v; codec() says which.
  VideoWriter(const std::string& path, int width, int height, double fps = 20.0);
  ~VideoWriter();  // closes the file
  VideoWriter(const VideoWriter&) = delete;
  VideoWriter& operator=(const VideoWriter&) = delete;

  // Appends one frame (RGB or greyscale HWC uint8). A size other than the writer's throws.
  void write(const Image& frame);
  void close();  // flushes; idempotent
  int frames_written() const { return frames_; }
  const std::string& path() const { return path_; }
  const std::string& codec() const { return codec_; }  // "avc1" or "mp4v"

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_, codec_;
  int width_, height_, frames_ = 0;
};

// Writes an RGB (or greyscale) image as PNG. Throws std::runtime_error naming the path on failure.
void write_png(const std::string& path, const Image& image);
// Reads a PNG/JPEG as RGB. Throws std::runtime_error naming the path if it cannot be read.
Image read_image(const std::string& path);

// Images of the same height placed left to right (several cameras of one moment in one frame).
// Throws std::invalid_argument for none, or for heights or channel counts that differ.
Image side_by_side(const std::vector<Image>& images);

// Checks that pixels.size() == height * width * channels and channels is 1 or 3.
void check_image(const Image& image, const std::string& what);

}  // namespace qwm::envs
