#include "envs/render/offscreen_renderer.h"

#include <GL/osmesa.h>
#include <mujoco/mujoco.h>

#include <algorithm>
#include <cstring>
#include <stdexcept>

namespace qwm::envs {
namespace {

constexpr int kMaxImageSide = 8192;  // well under OSMesa's limit; larger is surely a typo
constexpr int kMaxSceneGeoms = 4000;

std::string joined_camera_names(const mjModel* model) {
  std::string names;
  for (const auto& name : camera_names(model)) names += (names.empty() ? "" : ", ") + name;
  return names.empty() ? "(none)" : names;
}

}  // namespace

std::vector<std::string> camera_names(const mjModel* model) {
  std::vector<std::string> names;
  for (int i = 0; i < model->ncam; ++i) names.emplace_back(mj_id2name(model, mjOBJ_CAMERA, i));
  return names;
}

struct OffscreenRenderer::Gl {
  OSMesaContext context = nullptr;
  std::vector<unsigned char> window_buffer;  // OSMesa needs one; MuJoCo draws into its own FBO
  mjvScene scene;
  mjvOption option;
  mjrContext mjr;
  std::vector<unsigned char> bottom_up_rgb;  // glReadPixels order, flipped into the Image
  bool scene_made = false, mjr_made = false;

  void make_current(int width, int height) {
    if (!OSMesaMakeCurrent(context, window_buffer.data(), GL_UNSIGNED_BYTE, width, height)) {
      throw std::runtime_error("OffscreenRenderer: OSMesaMakeCurrent failed (out of memory?)");
    }
  }
};

OffscreenRenderer::OffscreenRenderer(const mjModel* model, int width, int height,
                                     RenderOptions options)
    : model_(model), width_(width), height_(height), options_(options), gl_(new Gl) {
  if (model == nullptr) throw std::invalid_argument("OffscreenRenderer: model is null");
  if (width <= 0 || height <= 0 || width > kMaxImageSide || height > kMaxImageSide) {
    throw std::invalid_argument("OffscreenRenderer: image size " + std::to_string(width) + "x" +
                                std::to_string(height) + " is invalid; use 1.." +
                                std::to_string(kMaxImageSide) + " pixels per side");
  }
  // RGBA, 24-bit depth, 8-bit stencil (MuJoCo's requirements), no accumulation buffer.
  gl_->context = OSMesaCreateContextExt(OSMESA_RGBA, 24, 8, 0, nullptr);
  if (gl_->context == nullptr) {
    throw std::runtime_error("OffscreenRenderer: OSMesaCreateContextExt failed; is libOSMesa "
                             "(Debian libosmesa6) installed?");
  }
  gl_->window_buffer.resize(static_cast<size_t>(width) * height * 4);
  gl_->bottom_up_rgb.resize(static_cast<size_t>(width) * height * 3);
  try {
    gl_->make_current(width, height);
    // MuJoCo sizes its offscreen framebuffer from vis.global.offwidth/offheight (and its
    // multisampling from vis.quality.offsamples) when the context is made: set them on a
    // private copy so that the caller's (possibly shared) model stays untouched.
    mjModel* sized = mj_copyModel(nullptr, model);
    if (sized == nullptr) throw std::runtime_error("OffscreenRenderer: cannot copy the model");
    sized->vis.global.offwidth = width;
    sized->vis.global.offheight = height;
    sized->vis.quality.offsamples = options.multisample ? std::max(4, model->vis.quality.offsamples) : 0;
    mjv_defaultOption(&gl_->option);
    mjv_defaultScene(&gl_->scene);
    mjr_defaultContext(&gl_->mjr);
    mjv_makeScene(model, &gl_->scene, kMaxSceneGeoms);
    gl_->scene_made = true;
    mjr_makeContext(sized, &gl_->mjr, mjFONTSCALE_100);
    gl_->mjr_made = true;
    mj_deleteModel(sized);
    mjr_setBuffer(mjFB_OFFSCREEN, &gl_->mjr);
    if (gl_->mjr.currentBuffer != mjFB_OFFSCREEN || gl_->mjr.offWidth < width ||
        gl_->mjr.offHeight < height) {
      throw std::runtime_error("OffscreenRenderer: the GL context has no offscreen framebuffer of " +
                               std::to_string(width) + "x" + std::to_string(height));
    }
  } catch (...) {
    if (gl_->mjr_made) mjr_freeContext(&gl_->mjr);
    if (gl_->scene_made) mjv_freeScene(&gl_->scene);
    OSMesaDestroyContext(gl_->context);
    throw;
  }
}

OffscreenRenderer::~OffscreenRenderer() {
  if (!gl_) return;
  // mjr_freeContext deletes GL objects: the context must be current.
  if (OSMesaMakeCurrent(gl_->context, gl_->window_buffer.data(), GL_UNSIGNED_BYTE, width_,
                        height_)) {
    mjr_freeContext(&gl_->mjr);
  }
  mjv_freeScene(&gl_->scene);
  OSMesaDestroyContext(gl_->context);
}

Image OffscreenRenderer::render(const mjData* data, const std::string& camera) {
  return std::move(render(data, std::vector<std::string>{camera}).front());
}

std::vector<Image> OffscreenRenderer::render(const mjData* data,
                                             const std::vector<std::string>& cameras) {
  if (data == nullptr) throw std::invalid_argument("OffscreenRenderer::render: data is null");
  std::vector<mjvCamera> views(cameras.size());
  for (size_t i = 0; i < cameras.size(); ++i) {
    mjvCamera& view = views[i];
    mjv_defaultCamera(&view);
    if (cameras[i] == "free") {
      view.type = mjCAMERA_FREE;
      for (int k = 0; k < 3; ++k) view.lookat[k] = model_->stat.center[k];
      view.distance = 1.5 * model_->stat.extent;
      view.azimuth = model_->vis.global.azimuth;
      view.elevation = model_->vis.global.elevation;
      continue;
    }
    const int id = mj_name2id(model_, mjOBJ_CAMERA, cameras[i].c_str());
    if (id < 0) {
      throw std::invalid_argument("unknown camera '" + cameras[i] + "'; the model's cameras are: " +
                                  joined_camera_names(model_) + " (or 'free')");
    }
    view.type = mjCAMERA_FIXED;
    view.fixedcamid = id;
  }

  gl_->make_current(width_, height_);
  mjr_setBuffer(mjFB_OFFSCREEN, &gl_->mjr);
  const mjrRect viewport{0, 0, width_, height_};
  const size_t row_bytes = static_cast<size_t>(width_) * 3;
  std::vector<Image> images;
  images.reserve(cameras.size());
  for (auto& view : views) {
    // mjv_updateScene only reads the state; MuJoCo's API just isn't const-correct.
    mjv_updateScene(model_, const_cast<mjData*>(data), &gl_->option, nullptr, &view, mjCAT_ALL,
                    &gl_->scene);
    gl_->scene.flags[mjRND_SHADOW] = options_.shadows ? 1 : 0;
    mjr_render(viewport, &gl_->scene, &gl_->mjr);
    mjr_readPixels(gl_->bottom_up_rgb.data(), nullptr, viewport, &gl_->mjr);
    Image image;
    image.height = height_;
    image.width = width_;
    image.channels = 3;
    image.pixels.resize(row_bytes * height_);
    for (int row = 0; row < height_; ++row) {  // GL's row 0 is the bottom
      std::memcpy(image.pixels.data() + row * row_bytes,
                  gl_->bottom_up_rgb.data() + (height_ - 1 - row) * row_bytes, row_bytes);
    }
    images.push_back(std::move(image));
  }
  return images;
}

}  // namespace qwm::envs
