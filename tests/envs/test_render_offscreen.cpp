// Offscreen rendering of a tiny scene whose picture is known by hand: a red box in front of a
// fixed camera on a grey background, a blue box above it.
#include <gtest/gtest.h>
#include <unistd.h>
#include <mujoco/mujoco.h>

#include <cstdio>
#include <fstream>
#include <memory>
#include <thread>

#include "envs/render/offscreen_renderer.h"

namespace qwm::envs {
namespace {

// Camera at y = -1.5 looking along +y with z up; red box at the origin, blue box at z = 0.35.
// No offwidth/offheight in <visual>: the renderer must size its buffer itself.
constexpr const char* kSceneXml = R"(
<mujoco>
  <visual><quality shadowsize="0" offsamples="0"/><headlight ambient="0.6 0.6 0.6"/></visual>
  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1"/>
    <geom name="red" type="box" size="0.1 0.1 0.1" rgba="1 0 0 1"/>
    <geom name="blue" type="box" pos="0 0 0.35" size="0.1 0.1 0.05" rgba="0 0 1 1"/>
    <camera name="front" pos="0 -1.5 0" xyaxes="1 0 0 0 0 1" fovy="45"/>
    <camera name="side" pos="1.5 0 0" xyaxes="0 1 0 0 0 1"/>
  </worldbody>
</mujoco>)";

struct ModelDeleter {
  void operator()(mjModel* m) const { mj_deleteModel(m); }
};
struct DataDeleter {
  void operator()(mjData* d) const { mj_deleteData(d); }
};

std::unique_ptr<mjModel, ModelDeleter> load_scene() {
  const std::string path = testing::TempDir() + std::to_string(::getpid()) + "_render_scene.xml";
  std::ofstream(path) << kSceneXml;
  char error[1000] = "";
  mjModel* model = mj_loadXML(path.c_str(), nullptr, error, sizeof(error));
  EXPECT_NE(model, nullptr) << error;
  return std::unique_ptr<mjModel, ModelDeleter>(model);
}

struct Rgb {
  int r, g, b;
};
Rgb pixel(const Image& image, int row, int col) {
  const uint8_t* p = image.pixels.data() + (static_cast<size_t>(row) * image.width + col) * 3;
  return {p[0], p[1], p[2]};
}
bool is_red(Rgb c) { return c.r > 100 && c.r > 2 * c.g && c.r > 2 * c.b; }
bool is_blue(Rgb c) { return c.b > 100 && c.b > 2 * c.r && c.b > 2 * c.g; }

class OffscreenRendererTest : public testing::Test {
 protected:
  void SetUp() override {
    model_ = load_scene();
    ASSERT_TRUE(model_);
    data_.reset(mj_makeData(model_.get()));
    mj_forward(model_.get(), data_.get());
  }
  std::unique_ptr<mjModel, ModelDeleter> model_;
  std::unique_ptr<mjData, DataDeleter> data_;
};

TEST_F(OffscreenRendererTest, RedBoxInTheCentreBlueBoxAboveIt) {
  OffscreenRenderer renderer(model_.get(), 96, 64);
  const Image image = renderer.render(data_.get(), "front");
  ASSERT_EQ(image.height, 64);
  ASSERT_EQ(image.width, 96);
  ASSERT_EQ(image.channels, 3);
  ASSERT_EQ(image.pixels.size(), 96u * 64u * 3u);
  EXPECT_TRUE(is_red(pixel(image, 32, 48)));
  EXPECT_FALSE(is_red(pixel(image, 32, 2))) << "the box is 0.2 m wide at 1.5 m: not the edge";
  // The blue box is above the red one: it must appear in the upper half (row 0 = top).
  int blue_top = 0, blue_bottom = 0;
  for (int row = 0; row < 64; ++row) {
    (row < 32 ? blue_top : blue_bottom) += is_blue(pixel(image, row, 48)) ? 1 : 0;
  }
  EXPECT_GT(blue_top, 0);
  EXPECT_EQ(blue_bottom, 0);
}

TEST_F(OffscreenRendererTest, PixelsAreNotAllOneColourAndRenderingIsDeterministic) {
  OffscreenRenderer renderer(model_.get(), 64, 64);
  const Image a = renderer.render(data_.get(), "front");
  const Image b = renderer.render(data_.get(), "front");
  EXPECT_EQ(a.pixels, b.pixels);
  bool varies = false;
  for (size_t i = 3; i < a.pixels.size() && !varies; ++i) varies = a.pixels[i] != a.pixels[i % 3];
  EXPECT_TRUE(varies);
}

TEST_F(OffscreenRendererTest, CamerasDifferAndFreeCameraWorks) {
  OffscreenRenderer renderer(model_.get(), 64, 64);
  const auto images = renderer.render(data_.get(), std::vector<std::string>{"front", "side", "free"});
  ASSERT_EQ(images.size(), 3u);
  EXPECT_TRUE(is_red(pixel(images[1], 32, 32)));  // the side camera also looks at the red box
  EXPECT_NE(images[0].pixels, images[2].pixels);
}

TEST_F(OffscreenRendererTest, ImageLargerThanTheModelsDefaultOffscreenBuffer) {
  ASSERT_LT(model_->vis.global.offwidth, 800);  // MuJoCo's default is 640 x 480
  OffscreenRenderer renderer(model_.get(), 800, 600);
  const Image image = renderer.render(data_.get(), "front");
  EXPECT_EQ(image.width, 800);
  EXPECT_TRUE(is_red(pixel(image, 300, 400)));
  EXPECT_LT(model_->vis.global.offwidth, 800) << "the caller's model must stay untouched";
}

TEST_F(OffscreenRendererTest, UnknownCameraListsTheModelsCameras) {
  OffscreenRenderer renderer(model_.get(), 32, 32);
  try {
    renderer.render(data_.get(), "agentview");
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("agentview"), std::string::npos) << message;
    EXPECT_NE(message.find("front, side"), std::string::npos) << message;
  }
}

TEST_F(OffscreenRendererTest, InvalidSizeIsAnError) {
  EXPECT_THROW(OffscreenRenderer(model_.get(), 0, 64), std::invalid_argument);
  EXPECT_THROW(OffscreenRenderer(model_.get(), 64, -1), std::invalid_argument);
  EXPECT_THROW(OffscreenRenderer(nullptr, 64, 64), std::invalid_argument);
}

TEST_F(OffscreenRendererTest, TwoRenderersOnTwoThreadsAgree) {
  OffscreenRenderer first(model_.get(), 48, 48);
  Image on_thread;
  std::thread worker([&] {
    OffscreenRenderer second(model_.get(), 48, 48);
    on_thread = second.render(data_.get(), "front");
  });
  const Image here = first.render(data_.get(), "front");
  worker.join();
  EXPECT_EQ(here.pixels, on_thread.pixels);
}

TEST_F(OffscreenRendererTest, ShadowsOptionChangesNothingAboutTheSize) {
  OffscreenRenderer pretty(model_.get(), 40, 30, RenderOptions{true, true});
  const Image image = pretty.render(data_.get(), "front");
  EXPECT_EQ(image.pixels.size(), 40u * 30u * 3u);
  EXPECT_TRUE(is_red(pixel(image, 15, 20)));
}

}  // namespace
}  // namespace qwm::envs
