#pragma once
// Headless rendering of a MuJoCo scene into uint8 RGB images (HWC, row 0 = top) through an
// OSMesa software GL context: no display, no GPU needed.
#include <memory>
#include <string>
#include <vector>

#include "envs/env.h"

namespace qwm::envs {

struct RenderOptions {
  // Observation cameras want neither: shadows and 4x multisampling cost ~7x per 128x128 frame
  // (12 ms vs 1.6 ms measured). Turn them on for pictures meant for people.
  bool shadows = false;
  bool multisample = false;
};

// Owns an OSMesa context, a MuJoCo GL context sized to the image and a scene. The context is
// made current inside render(), so a renderer may move between threads, but one renderer must
// not be used by two threads at the same time. The model must outlive the renderer.
class OffscreenRenderer {
 public:
  // Throws std::invalid_argument for a non-positive size, std::runtime_error if no GL context
  // can be created. The offscreen framebuffer is sized to width x height whatever the model's
  // <visual><global offwidth/offheight> say (the renderer sets them on a private copy).
  OffscreenRenderer(const mjModel* model, int width, int height, RenderOptions options = {});
  ~OffscreenRenderer();
  OffscreenRenderer(const OffscreenRenderer&) = delete;
  OffscreenRenderer& operator=(const OffscreenRenderer&) = delete;

  // Renders `camera` (a camera name of the model, or "free" for MuJoCo's default free camera
  // looking at the model centre). Unknown camera -> std::invalid_argument listing the cameras.
  Image render(const mjData* data, const std::string& camera);
  // Several cameras of the same state, one scene update per camera.
  std::vector<Image> render(const mjData* data, const std::vector<std::string>& cameras);

  int width() const { return width_; }
  int height() const { return height_; }
  const mjModel* model() const { return model_; }

 private:
  struct Gl;  // OSMesa + mjr/mjv state, kept out of this header
  const mjModel* model_;
  int width_, height_;
  RenderOptions options_;
  std::unique_ptr<Gl> gl_;
};

// The names of the cameras of a model, in model order.
std::vector<std::string> camera_names(const mjModel* model);

}  // namespace qwm::envs
