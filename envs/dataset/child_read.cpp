#include "envs/dataset/child_read.h"

#include <fcntl.h>
#include <hdf5.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <stdexcept>

namespace qwm::envs::dataset::detail {
namespace {

// The child's answer on the pipe: a status byte (0 strings, 1 an error message), a count, then
// each string as its length and its bytes.
void put(std::string& out, uint64_t n) { out.append(reinterpret_cast<const char*>(&n), sizeof n); }

void write_all(int fd, const std::string& bytes) {
  for (size_t done = 0; done < bytes.size();) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n <= 0 && errno != EINTR) return;
    if (n > 0) done += static_cast<size_t>(n);
  }
}

std::string error_answer(const std::string& message) {
  std::string out(1, '\1');
  put(out, 1);
  put(out, message.size());
  return out + message;
}

[[noreturn]] void run_child(int fd, const std::function<std::vector<std::string>()>& read) {
  const int null = ::open("/dev/null", O_WRONLY);  // a sanitizer's or libhdf5's report stays out of our one line
  if (null >= 0) ::dup2(null, STDERR_FILENO);
  std::string out;
  try {
    const auto strings = read();
    out.push_back('\0');
    put(out, strings.size());
    for (const auto& s : strings) {
      put(out, s.size());
      out += s;
    }
  } catch (const std::exception& e) {
    out = error_answer(e.what());
  } catch (...) {
    out = error_answer("an error that is not a std::exception");
  }
  write_all(fd, out);
  ::_exit(0);  // no destructors, no atexit handlers of the parent's libraries
}

// Everything the child writes until it closes the pipe, or false at the deadline.
bool read_until_closed(int fd, std::string& bytes, std::chrono::steady_clock::time_point deadline) {
  char buffer[65536];
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return false;
    pollfd p{fd, POLLIN, 0};
    const int ready = ::poll(&p, 1, static_cast<int>(left.count()));
    if (ready == 0) return false;  // the deadline
    if (ready < 0) {
      if (errno == EINTR) continue;
      return true;  // poll failed: decode what came
    }
    const ssize_t n = ::read(fd, buffer, sizeof buffer);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return true;
    bytes.append(buffer, static_cast<size_t>(n));
  }
}

std::vector<std::string> decode(const std::string& bytes, const std::string& what) {
  size_t at = 1;
  auto take = [&](size_t n) {
    if (bytes.size() < at + n) throw std::runtime_error(what + ": the reading process's answer was cut short");
    const std::string part = bytes.substr(at, n);
    at += n;
    return part;
  };
  auto number = [&] {
    uint64_t n = 0;
    std::memcpy(&n, take(sizeof n).data(), sizeof n);
    return n;
  };
  if (bytes.empty()) throw std::runtime_error(what + ": the reading process gave no answer");
  std::vector<std::string> strings(number());
  for (auto& s : strings) s = take(number());
  if (bytes[0] == '\1') throw std::runtime_error(strings.at(0));
  return strings;
}

herr_t visit_attribute(hid_t object, const char* name, const H5A_info_t*, void*) {
  const hid_t attribute = H5Aopen(object, name, H5P_DEFAULT);
  if (attribute < 0) return 0;
  const hid_t type = H5Aget_type(attribute), space = H5Aget_space(attribute);
  if (type >= 0) H5Tclose(type);
  if (space >= 0) H5Sclose(space);
  H5Aclose(attribute);
  return 0;
}

// The walk also reads the values of small datasets (the low-dim arrays, not the images), where
// libhdf5 has read freed memory too (H5D__select_read, found by fuzz_libero), within a budget.
constexpr double kWalkReadBytes = 1 << 20, kWalkBudgetBytes = 64 << 20;

void read_small_dataset(hid_t dataset, hid_t type, hid_t space, double& budget) {
  const hid_t native = H5Tget_native_type(type, H5T_DIR_DEFAULT);
  if (native < 0) return;
  const double bytes = static_cast<double>(H5Sget_simple_extent_npoints(space)) * static_cast<double>(H5Tget_size(native));
  if (bytes > 0 && bytes <= kWalkReadBytes && bytes <= budget) {
    budget -= bytes;
    std::vector<char> values(static_cast<size_t>(bytes));
    H5Dread(dataset, native, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data());
  }
  H5Tclose(native);
}

// Lookups by name walk a group's symbol table and local heap another way than iteration does
// (H5G__stab_lookup: libhdf5 copied into a failed allocation there, found by fuzz_libero): each
// child's name and the names our readers ask for are looked up once.
herr_t look_up_link(hid_t group, const char* name, const H5L_info_t*, void*) {
  H5Lexists(group, name, H5P_DEFAULT);
  H5O_info_t info;
  H5Oget_info_by_name2(group, name, &info, H5O_INFO_BASIC, H5P_DEFAULT);
  return 0;
}

void look_up_names(hid_t group) {
  hsize_t at = 0;
  H5Literate(group, H5_INDEX_NAME, H5_ITER_NATIVE, &at, look_up_link, nullptr);
  for (const char* name : {"data", "mask", "obs", "next_obs", "actions", "states"}) H5Lexists(group, name, H5P_DEFAULT);
}

herr_t visit_object(hid_t root, const char* name, const H5O_info_t* info, void* budget) {
  const hid_t object = H5Oopen(root, name, H5P_DEFAULT);
  if (object < 0) return 0;
  if (info->type == H5O_TYPE_GROUP) look_up_names(object);
  hsize_t at = 0;
  H5Aiterate2(object, H5_INDEX_NAME, H5_ITER_NATIVE, &at, visit_attribute, nullptr);
  if (info->type == H5O_TYPE_DATASET) {
    const hid_t type = H5Dget_type(object), space = H5Dget_space(object), plist = H5Dget_create_plist(object);
    if (type >= 0 && space >= 0) read_small_dataset(object, type, space, *static_cast<double*>(budget));
    for (const hid_t id : {type, space, plist})
      if (id >= 0) H5Idec_ref(id);
  }
  H5Oclose(object);
  return 0;  // keep going: the reader after this reports what fails
}

}  // namespace

void walk_metadata_in_child(const std::string& path) {
  read_strings_in_child(
      [&] {
        H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
        const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
        if (file >= 0) {
          double budget = kWalkBudgetBytes;
          look_up_names(file);  // the root's names, even when the visit stops at its first error
          H5Ovisit2(file, H5_INDEX_NAME, H5_ITER_NATIVE, visit_object, &budget, H5O_INFO_ALL);
          H5Fclose(file);
        }
        return std::vector<std::string>{};
      },
      "'" + path + "': its metadata", std::chrono::seconds(10), "a corrupt object header or global heap");
}

std::vector<std::string> read_strings_in_child(const std::function<std::vector<std::string>()>& read,
                                               const std::string& what, std::chrono::milliseconds limit,
                                               const std::string& suspect) {
  int fds[2];
  if (::pipe(fds) != 0) throw std::runtime_error(what + ": cannot create a pipe: " + std::strerror(errno));
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    throw std::runtime_error(what + ": cannot fork to read it: " + std::strerror(errno));
  }
  if (pid == 0) {
    ::close(fds[0]);
    run_child(fds[1], read);
  }
  ::close(fds[1]);
  std::string bytes;
  const bool finished = read_until_closed(fds[0], bytes, std::chrono::steady_clock::now() + limit);
  ::close(fds[0]);
  if (!finished) ::kill(pid, SIGKILL);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (!finished)
    throw std::runtime_error(what + ": libhdf5 did not finish reading it in " + std::to_string(limit.count()) +
                             " ms (" + suspect + "?)");
  if (WIFSIGNALED(status))
    throw std::runtime_error(what + ": libhdf5 crashed reading it (signal " + std::to_string(WTERMSIG(status)) +
                             "; " + suspect + "?)");
  if (bytes.empty() && WIFEXITED(status) && WEXITSTATUS(status) != 0)  // e.g. a sanitizer's report
    throw std::runtime_error(what + ": the reading process ended with status " + std::to_string(WEXITSTATUS(status)) +
                             " (" + suspect + "?)");
  return decode(bytes, what);
}

}  // namespace qwm::envs::dataset::detail
