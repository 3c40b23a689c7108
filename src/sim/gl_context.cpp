#include "sim/gl_context.h"

#include <EGL/egl.h>
#include <GL/osmesa.h>
#include <dlfcn.h>

#include <cstdlib>
#include <mutex>
#include <vector>

#include <fmt/format.h>

#include "core/error.h"

namespace fibertune::sim {
namespace {

constexpr unsigned kGlUnsignedByte = 0x1401;  // GL_UNSIGNED_BYTE

std::string other_backend_hint(GlBackend b) {
  return b == GlBackend::kOsMesa ? "pick --renderer egl (libEGL, Debian: libegl1)"
                                 : "pick --renderer osmesa (libOSMesa, Debian: libosmesa6)";
}

// The process's one platform library, opened once.
struct Platform {
  GlBackend backend;
  void* handle = nullptr;
};

Platform& platform(GlBackend backend) {
  static std::mutex mutex;
  static std::unique_ptr<Platform> loaded;
  std::lock_guard<std::mutex> lock(mutex);
  if (loaded) {
    check(loaded->backend == backend, "renderer ", gl_backend_name(backend), ": this process ", "already renders with ",
          gl_backend_name(loaded->backend),
          " (MuJoCo binds to one GL platform per process); use the same --renderer throughout");
    return *loaded;
  }
  const char* names[2] = {nullptr, nullptr};
  if (backend == GlBackend::kOsMesa) {
    names[0] = "libOSMesa.so.8";
    names[1] = "libOSMesa.so";
  } else {
    // Mesa's EGL needs the surfaceless platform when there is no display (eglInitialize fails
    // with EGL_NOT_INITIALIZED otherwise). Respect a user's explicit choice.
    setenv("EGL_PLATFORM", "surfaceless", 0);
    names[0] = "libEGL.so.1";
    names[1] = "libEGL.so";
  }
  void* handle = nullptr;
  for (const char* n : names) {
    // RTLD_GLOBAL so that MuJoCo's scan of loaded libraries finds it.
    handle = dlopen(n, RTLD_NOW | RTLD_GLOBAL);
    if (handle) break;
  }
  check(handle != nullptr, "renderer ", gl_backend_name(backend), ": cannot load ", names[0], " (", dlerror(),
        "); install it or ", other_backend_hint(backend));
  loaded = std::make_unique<Platform>(Platform{backend, handle});
  return *loaded;
}

template <typename F>
F symbol(void* handle, const char* name, GlBackend backend) {
  void* p = dlsym(handle, name);
  check(p != nullptr, "renderer ", gl_backend_name(backend), ": the library lacks ", name, "; ",
        other_backend_hint(backend));
  return reinterpret_cast<F>(p);
}

}  // namespace

GlBackend parse_gl_backend(const std::string& name) {
  if (name == "osmesa") return GlBackend::kOsMesa;
  if (name == "egl") return GlBackend::kEgl;
  fail("unknown renderer '", name, "' (expected osmesa or egl)");
}

std::string gl_backend_name(GlBackend backend) { return backend == GlBackend::kOsMesa ? "osmesa" : "egl"; }

struct GlContext::State {
  // OSMesa
  OSMesaContext osmesa = nullptr;
  std::vector<unsigned char> buffer;
  int width = 0, height = 0;
  decltype(&OSMesaMakeCurrent) osmesa_make_current = nullptr;
  decltype(&OSMesaDestroyContext) osmesa_destroy = nullptr;
  // EGL
  EGLDisplay display = EGL_NO_DISPLAY;
  EGLContext egl = EGL_NO_CONTEXT;
  decltype(&eglMakeCurrent) egl_make_current = nullptr;
  decltype(&eglDestroyContext) egl_destroy = nullptr;
};

GlContext::GlContext(GlBackend backend, int width, int height) : backend_(backend), state_(std::make_unique<State>()) {
  void* lib = platform(backend).handle;
  auto& s = *state_;
  if (backend == GlBackend::kOsMesa) {
    auto create = symbol<decltype(&OSMesaCreateContextExt)>(lib, "OSMesaCreateContextExt", backend);
    s.osmesa_make_current = symbol<decltype(&OSMesaMakeCurrent)>(lib, "OSMesaMakeCurrent", backend);
    s.osmesa_destroy = symbol<decltype(&OSMesaDestroyContext)>(lib, "OSMesaDestroyContext", backend);
    s.osmesa = create(OSMESA_RGBA, 24, 8, 0, nullptr);
    check(s.osmesa != nullptr, "renderer osmesa: OSMesaCreateContextExt failed; ", other_backend_hint(backend));
    s.width = width;
    s.height = height;
    s.buffer.assign(static_cast<size_t>(width) * height * 4, 0);
  } else {
    auto get_display = symbol<decltype(&eglGetDisplay)>(lib, "eglGetDisplay", backend);
    auto initialize = symbol<decltype(&eglInitialize)>(lib, "eglInitialize", backend);
    auto choose = symbol<decltype(&eglChooseConfig)>(lib, "eglChooseConfig", backend);
    auto bind_api = symbol<decltype(&eglBindAPI)>(lib, "eglBindAPI", backend);
    auto create = symbol<decltype(&eglCreateContext)>(lib, "eglCreateContext", backend);
    auto get_error = symbol<decltype(&eglGetError)>(lib, "eglGetError", backend);
    s.egl_make_current = symbol<decltype(&eglMakeCurrent)>(lib, "eglMakeCurrent", backend);
    s.egl_destroy = symbol<decltype(&eglDestroyContext)>(lib, "eglDestroyContext", backend);
    s.display = get_display(EGL_DEFAULT_DISPLAY);
    EGLint major = 0, minor = 0;
    check(s.display != EGL_NO_DISPLAY && initialize(s.display, &major, &minor),
          "renderer egl: eglInitialize failed (EGL error 0x", fmt::format("{:x}", get_error()),
          "; EGL_PLATFORM=", std::getenv("EGL_PLATFORM") ? std::getenv("EGL_PLATFORM") : "", "); ",
          other_backend_hint(backend));
    const EGLint attributes[] = {EGL_RED_SIZE,
                                 8,
                                 EGL_GREEN_SIZE,
                                 8,
                                 EGL_BLUE_SIZE,
                                 8,
                                 EGL_ALPHA_SIZE,
                                 8,
                                 EGL_DEPTH_SIZE,
                                 24,
                                 EGL_STENCIL_SIZE,
                                 8,
                                 EGL_SURFACE_TYPE,
                                 EGL_PBUFFER_BIT,
                                 EGL_RENDERABLE_TYPE,
                                 EGL_OPENGL_BIT,
                                 EGL_NONE};
    EGLConfig config = nullptr;
    EGLint count = 0;
    check(choose(s.display, attributes, &config, 1, &count) && count > 0,
          "renderer egl: no RGBA8 + depth24 OpenGL config; ", other_backend_hint(backend));
    check(bind_api(EGL_OPENGL_API), "renderer egl: eglBindAPI(EGL_OPENGL_API) failed; ", other_backend_hint(backend));
    s.egl = create(s.display, config, EGL_NO_CONTEXT, nullptr);
    check(s.egl != EGL_NO_CONTEXT, "renderer egl: eglCreateContext failed (EGL error 0x",
          fmt::format("{:x}", get_error()), "); ", other_backend_hint(backend));
  }
  make_current();
}

// The EGL display is the process's (eglGetDisplay returns the same one to every context), so
// it is not terminated here.
GlContext::~GlContext() {
  auto& s = *state_;
  if (s.osmesa) s.osmesa_destroy(s.osmesa);
  if (s.egl != EGL_NO_CONTEXT) {
    s.egl_make_current(s.display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    s.egl_destroy(s.display, s.egl);
  }
}

void GlContext::make_current() {
  auto& s = *state_;
  if (backend_ == GlBackend::kOsMesa) {
    check(s.osmesa_make_current(s.osmesa, s.buffer.data(), kGlUnsignedByte, s.width, s.height),
          "renderer osmesa: OSMesaMakeCurrent failed; ", other_backend_hint(backend_));
  } else {
    check(s.egl_make_current(s.display, EGL_NO_SURFACE, EGL_NO_SURFACE, s.egl),
          "renderer egl: eglMakeCurrent without a surface failed; ", other_backend_hint(backend_));
  }
}

}  // namespace fibertune::sim
