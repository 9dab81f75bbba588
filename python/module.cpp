// The Python module `qwm` (docs/python.md). C++ exceptions become Python exceptions carrying the
// project's one-line message (docs/python.md, "Errors"): std::invalid_argument -> ValueError,
// std::out_of_range -> IndexError, the rest -> RuntimeError; LibTorch's first line, no backtrace.
#include <GL/osmesa.h>
#include <H5Cpp.h>
#include <dlfcn.h>

#include "bindings.h"

namespace {

// LibTorch's message without its backtrace, and only its first line (the dispatcher lists every
// backend it knows after it).
std::string first_line(const c10::Error& e) {
  const std::string message = e.what_without_backtrace();
  return message.substr(0, message.find('\n'));
}

void translate_library_errors(std::exception_ptr error) {
  try {
    if (error) std::rethrow_exception(error);
  } catch (const c10::ValueError& e) {
    PyErr_SetString(PyExc_ValueError, first_line(e).c_str());
  } catch (const c10::IndexError& e) {
    PyErr_SetString(PyExc_IndexError, first_line(e).c_str());
  } catch (const c10::TypeError& e) {
    PyErr_SetString(PyExc_TypeError, first_line(e).c_str());
  } catch (const c10::Error& e) {
    PyErr_SetString(PyExc_RuntimeError, first_line(e).c_str());
  } catch (const H5::Exception& e) {  // not a std::exception
    PyErr_SetString(PyExc_RuntimeError, (e.getFuncName() + ": " + e.getDetailMsg()).c_str());
  }
}

// MuJoCo's GL loader looks the GL functions up in the process's global scope, where the qwm
// program has OSMesa; Python loads this module and its libraries with RTLD_LOCAL, so OSMesa is
// promoted to the global scope here (else rendering fails with "gladLoadGL error").
void expose_osmesa_globally() {
  Dl_info info{};
  if (dladdr(reinterpret_cast<void*>(&OSMesaGetProcAddress), &info) != 0 && info.dli_fname != nullptr)
    dlopen(info.dli_fname, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD);
}

}  // namespace

PYBIND11_MODULE(_qwm, m) {
  m.doc() = "QWM: the project's envs, trained runs with the search, and datasets (docs/python.md)";
  pybind11::register_exception_translator(&translate_library_errors);
  expose_osmesa_globally();
  qwm::python::bind_envs(m);
  qwm::python::bind_runs(m);
  qwm::python::bind_datasets(m);
  qwm::python::bind_search(m);
}
