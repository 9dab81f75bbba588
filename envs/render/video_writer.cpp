#include "envs/render/video_writer.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <algorithm>
#include <filesystem>
#include <stdexcept>

namespace qwm::envs {
namespace {

// OpenCV wants BGR; env images are RGB. Returns a BGR (or greyscale) Mat owning its pixels.
cv::Mat to_bgr(const Image& image) {
  cv::Mat view(image.height, image.width, image.channels == 3 ? CV_8UC3 : CV_8UC1,
               const_cast<uint8_t*>(image.pixels.data()));
  cv::Mat out;
  if (image.channels == 3) {
    cv::cvtColor(view, out, cv::COLOR_RGB2BGR);
  } else {
    out = view.clone();
  }
  return out;
}

}  // namespace

void check_image(const Image& image, const std::string& what) {
  if (image.height <= 0 || image.width <= 0 || (image.channels != 1 && image.channels != 3) ||
      image.pixels.size() != static_cast<size_t>(image.height) * image.width * image.channels) {
    throw std::invalid_argument(what + ": malformed image (" + std::to_string(image.height) + "x" +
                                std::to_string(image.width) + "x" +
                                std::to_string(image.channels) + " with " +
                                std::to_string(image.pixels.size()) +
                                " bytes); expected uint8 HWC with 1 or 3 channels");
  }
}

Image side_by_side(const std::vector<Image>& images) {
  if (images.empty()) throw std::invalid_argument("side_by_side: no image");
  Image out;
  out.height = images[0].height;
  out.channels = images[0].channels;
  for (const auto& image : images) {
    check_image(image, "side_by_side");
    if (image.height != out.height || image.channels != out.channels)
      throw std::invalid_argument("side_by_side: images of different heights or channel counts");
    out.width += image.width;
  }
  out.pixels.resize(static_cast<size_t>(out.width) * out.height * out.channels);
  size_t left = 0;  // bytes into a row of `out` where the next image starts
  for (const auto& image : images) {
    const size_t row_bytes = static_cast<size_t>(image.width) * image.channels;
    for (int row = 0; row < out.height; ++row)
      std::copy_n(image.pixels.begin() + row * row_bytes, row_bytes,
                  out.pixels.begin() + static_cast<size_t>(row) * out.width * out.channels + left);
    left += row_bytes;
  }
  return out;
}

struct VideoWriter::Impl {
  cv::VideoWriter writer;
};

VideoWriter::VideoWriter(const std::string& path, int width, int height, double fps)
    : impl_(new Impl), path_(path), width_(width), height_(height) {
  if (width <= 0 || height <= 0 || !(fps > 0)) {
    throw std::invalid_argument("VideoWriter: invalid size " + std::to_string(width) + "x" +
                                std::to_string(height) + " or fps for " + path);
  }
  const auto folder = std::filesystem::path(path).parent_path();
  if (!folder.empty() && !std::filesystem::is_directory(folder)) {
    throw std::runtime_error("cannot open video file '" + path + "' for writing: folder '" +
                             folder.string() + "' does not exist");
  }
  // H.264 plays in browsers, GitHub and Jupyter; it needs even sizes (4:2:0) and an encoder in
  // OpenCV's FFmpeg (Debian's links libx264). mp4v is the fallback.
  const cv::Size size(width, height);
  if (width % 2 == 0 && height % 2 == 0 &&
      impl_->writer.open(path, cv::CAP_FFMPEG, cv::VideoWriter::fourcc('a', 'v', 'c', '1'), fps, size, true)) {
    codec_ = "avc1";
    return;
  }
  const int mp4v = cv::VideoWriter::fourcc('m', 'p', '4', 'v');
  if (!impl_->writer.open(path, cv::CAP_FFMPEG, mp4v, fps, size, true) && !impl_->writer.open(path, mp4v, fps, size, true)) {
    throw std::runtime_error("cannot open video file '" + path +
                             "' for writing (does the folder exist and is it writable?)");
  }
  codec_ = "mp4v";
}

VideoWriter::~VideoWriter() { close(); }

void VideoWriter::write(const Image& frame) {
  check_image(frame, "VideoWriter " + path_);
  if (!impl_->writer.isOpened()) throw std::runtime_error("VideoWriter: " + path_ + " is closed");
  if (frame.width != width_ || frame.height != height_) {
    throw std::invalid_argument("VideoWriter " + path_ + ": frame is " +
                                std::to_string(frame.width) + "x" + std::to_string(frame.height) +
                                ", the video is " + std::to_string(width_) + "x" +
                                std::to_string(height_));
  }
  cv::Mat bgr = to_bgr(frame);
  if (frame.channels == 1) cv::cvtColor(bgr, bgr, cv::COLOR_GRAY2BGR);
  impl_->writer.write(bgr);
  ++frames_;
}

void VideoWriter::close() {
  if (impl_ && impl_->writer.isOpened()) impl_->writer.release();
}

void write_png(const std::string& path, const Image& image) {
  check_image(image, "write_png " + path);
  bool ok = false;
  try {
    ok = cv::imwrite(path, to_bgr(image));
  } catch (const cv::Exception& e) {
    throw std::runtime_error("cannot write image '" + path + "': " + e.what());
  }
  if (!ok) {
    throw std::runtime_error("cannot write image '" + path +
                             "' (does the folder exist, and does the name end in .png?)");
  }
}

Image read_image(const std::string& path) {
  cv::Mat bgr = cv::imread(path, cv::IMREAD_COLOR);
  if (bgr.empty()) throw std::runtime_error("cannot read image '" + path + "'");
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  Image image;
  image.height = rgb.rows;
  image.width = rgb.cols;
  image.channels = 3;
  image.pixels.assign(rgb.data, rgb.data + rgb.total() * 3);
  return image;
}

}  // namespace qwm::envs
