// A headless OpenGL context on the CPU for MuJoCo's offscreen renderer: OSMesa (default) or
// EGL without a display (Mesa's surfaceless platform). The platform library is opened at run
// time rather than linked, because mjr_makeContext takes its GL entry points from the first
// platform library it finds loaded in the process; linking both would let it pick the wrong
// one. For the same reason a process uses one backend: asking for the other after the first
// was loaded is an error.
// ref: so101_libero_calvin.md section 4 (offscreen rendering with Mesa 22.3).
#pragma once

#include <memory>
#include <string>

namespace fibertune::sim {

enum class GlBackend { kOsMesa, kEgl };

// "osmesa" / "egl"; parse throws fibertune::Error listing the choices.
GlBackend parse_gl_backend(const std::string& name);
std::string gl_backend_name(GlBackend backend);

class GlContext {
 public:
  // Creates a context (with a width x height colour buffer for OSMesa) and makes it current.
  // Throws fibertune::Error naming the backend, what failed, and how to pick the other one.
  GlContext(GlBackend backend, int width, int height);
  ~GlContext();
  GlContext(const GlContext&) = delete;
  GlContext& operator=(const GlContext&) = delete;

  // Makes this context current on the calling thread (several environments may share a
  // thread). Throws fibertune::Error on failure.
  void make_current();
  GlBackend backend() const { return backend_; }

 private:
  struct State;
  GlBackend backend_;
  std::unique_ptr<State> state_;
};

}  // namespace fibertune::sim
