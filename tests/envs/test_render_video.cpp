// MP4 and PNG writing: round trips through OpenCV's own readers.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cctype>
#include <cstdio>
#include <opencv2/videoio.hpp>

#include "envs/render/video_writer.h"

namespace qwm::envs {
namespace {

Image solid(int height, int width, uint8_t r, uint8_t g, uint8_t b) {
  Image image;
  image.height = height;
  image.width = width;
  image.channels = 3;
  image.pixels.resize(static_cast<size_t>(height) * width * 3);
  for (size_t i = 0; i < image.pixels.size(); i += 3) {
    image.pixels[i] = r;
    image.pixels[i + 1] = g;
    image.pixels[i + 2] = b;
  }
  return image;
}

// The codec a reader sees in the file, as four lower-case characters.
std::string fourcc_of(cv::VideoCapture& capture) {
  const auto code = static_cast<uint32_t>(capture.get(cv::CAP_PROP_FOURCC));
  std::string text;
  for (int i = 0; i < 4; ++i) text += static_cast<char>(std::tolower(static_cast<int>((code >> (8 * i)) & 0xff)));
  return text;
}

TEST(RenderVideo, PngRoundTripKeepsRgbOrder) {
  Image image = solid(8, 12, 200, 10, 30);
  image.pixels[0] = 0;  // top-left pixel differs: orientation survives too
  const std::string path = testing::TempDir() + std::to_string(::getpid()) + "_render_roundtrip.png";
  write_png(path, image);
  const Image back = read_image(path);
  EXPECT_EQ(back.height, 8);
  EXPECT_EQ(back.width, 12);
  EXPECT_EQ(back.pixels, image.pixels);  // PNG is lossless
}

TEST(RenderVideo, Mp4HasTheFramesWrittenInRgbOrder) {
  const std::string path = testing::TempDir() + std::to_string(::getpid()) + "_render_video.mp4";
  std::remove(path.c_str());
  std::string codec;
  {
    VideoWriter video(path, 64, 48, 20.0);
    for (int i = 0; i < 10; ++i) video.write(solid(48, 64, 220, 20, 20));
    EXPECT_EQ(video.frames_written(), 10);
    codec = video.codec();
  }
  cv::VideoCapture capture(path);
  ASSERT_TRUE(capture.isOpened());
  EXPECT_EQ(codec, "avc1") << "Debian's OpenCV encodes H.264 through FFmpeg's libx264";
  EXPECT_EQ(fourcc_of(capture), codec);
  EXPECT_EQ(static_cast<int>(capture.get(cv::CAP_PROP_FRAME_WIDTH)), 64);
  EXPECT_EQ(static_cast<int>(capture.get(cv::CAP_PROP_FRAME_HEIGHT)), 48);
  cv::Mat frame;
  int frames = 0;
  while (capture.read(frame)) {
    const cv::Vec3b bgr = frame.at<cv::Vec3b>(24, 32);
    EXPECT_GT(bgr[2], 150) << "red must stay red (RGB -> BGR conversion)";
    EXPECT_LT(bgr[0], 80);
    ++frames;
  }
  EXPECT_EQ(frames, 10);
}

// H.264 needs even sizes: an odd-sized video falls back to mp4v and still plays back (FFmpeg's
// MPEG-4 encoder rounds the width down to even: 33 -> 32).
TEST(RenderVideo, OddSizesFallBackToMp4v) {
  const std::string path = testing::TempDir() + std::to_string(::getpid()) + "_render_odd.mp4";
  {
    VideoWriter video(path, 33, 17);
    EXPECT_EQ(video.codec(), "mp4v");
    for (int i = 0; i < 3; ++i) video.write(solid(17, 33, 20, 220, 20));
  }
  cv::VideoCapture capture(path);
  ASSERT_TRUE(capture.isOpened());
  EXPECT_EQ(fourcc_of(capture), "mp4v");
  EXPECT_EQ(static_cast<int>(capture.get(cv::CAP_PROP_FRAME_HEIGHT)), 16);
  cv::Mat frame;
  int frames = 0;
  while (capture.read(frame)) ++frames;
  EXPECT_EQ(frames, 3);
}

TEST(RenderVideo, UnwritablePathIsAClearError) {
  try {
    VideoWriter video("/nonexistent-folder/x.mp4", 32, 32);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-folder/x.mp4"), std::string::npos);
  }
  EXPECT_THROW(write_png("/nonexistent-folder/x.png", solid(4, 4, 1, 2, 3)), std::runtime_error);
}

TEST(RenderVideo, WrongFrameSizeOrMalformedImageIsAnError) {
  const std::string path = testing::TempDir() + std::to_string(::getpid()) + "_render_wrong.mp4";
  VideoWriter video(path, 32, 32);
  EXPECT_THROW(video.write(solid(16, 32, 0, 0, 0)), std::invalid_argument);
  Image broken = solid(32, 32, 0, 0, 0);
  broken.pixels.pop_back();
  EXPECT_THROW(video.write(broken), std::invalid_argument);
  EXPECT_THROW(read_image(testing::TempDir() + std::to_string(::getpid()) + "_no-such-image.png"), std::runtime_error);
}

}  // namespace
}  // namespace qwm::envs
