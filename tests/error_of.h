#pragma once
// What a call throws, for tests of one-line errors: the message of the exception of type E (or a
// subclass) that `action` throws, or "(no error)". Any other exception escapes and fails the test.
#include <exception>
#include <functional>
#include <string>

namespace qwm::test_util {

template <class E = std::exception>
std::string error_of(const std::function<void()>& action) {
  try {
    action();
  } catch (const E& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace qwm::test_util
