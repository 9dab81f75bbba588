#include "qwm/distributed.h"

#include <fmt/format.h>
#include <glog/logging.h>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#if defined(QWM_WITH_NCCL)
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif
#include <torch/torch.h>

#include <cstdlib>
#include <string>

namespace qwm {

namespace {

// The first line of an error (c10d's carry LibTorch's trace below it).
std::string first_line(const std::exception& e) {
  const std::string what = e.what();
  return what.substr(0, what.find('\n'));
}

// c10d logs every failed connection attempt through glog before it throws; the DistributedError
// says it in one line, so the log stays quiet while the processes meet.
class QuietLog {
 public:
  QuietLog() : saved_(FLAGS_minloglevel) { FLAGS_minloglevel = google::GLOG_FATAL; }
  ~QuietLog() { FLAGS_minloglevel = saved_; }

 private:
  int saved_;
};

int integer_variable(const char* name, int fallback, int low, int high) {
  const char* text = std::getenv(name);
  if (text == nullptr || *text == '\0') return fallback;
  char* end = nullptr;
  const long value = std::strtol(text, &end, 10);
  if (*end != '\0' || value < low || value > high)
    throw DistributedError(fmt::format("{}='{}': expected an integer in [{}, {}]", name, text, low, high));
  return static_cast<int>(value);
}

}  // namespace

DistributedEnv distributed_env_from_environment(int default_timeout_s) {
  DistributedEnv env;
  env.world_size = integer_variable("WORLD_SIZE", 1, 1, 1 << 20);
  env.timeout = std::chrono::seconds(integer_variable("QWM_DIST_TIMEOUT_S", default_timeout_s, 1, 86400));
  if (!env.distributed()) return env;
  if (std::getenv("RANK") == nullptr) throw DistributedError("WORLD_SIZE > 1 but RANK is not set");
  env.rank = integer_variable("RANK", 0, 0, env.world_size - 1);
  env.local_rank = integer_variable("LOCAL_RANK", env.rank, 0, 1 << 20);
  const char* addr = std::getenv("MASTER_ADDR");
  if (addr == nullptr || *addr == '\0') throw DistributedError("WORLD_SIZE > 1 but MASTER_ADDR is not set");
  env.master_addr = addr;
  if (std::getenv("MASTER_PORT") == nullptr) throw DistributedError("WORLD_SIZE > 1 but MASTER_PORT is not set");
  env.master_port = integer_variable("MASTER_PORT", 0, 1, 65535);
  return env;
}

struct ProcessGroup::Impl {
  c10::intrusive_ptr<c10d::TCPStore> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;
#if defined(QWM_WITH_NCCL)
  c10::intrusive_ptr<c10d::ProcessGroupNCCL> nccl;
#endif
};

ProcessGroup::ProcessGroup(const DistributedEnv& env) : env_(env), impl_(std::make_unique<Impl>()) {
  const auto where = fmt::format("{}:{}", env.master_addr, env.master_port);
  const auto seconds = std::chrono::duration_cast<std::chrono::seconds>(env.timeout).count();
  const QuietLog quiet;
  try {
    c10d::TCPStoreOptions options;
    options.port = static_cast<std::uint16_t>(env.master_port);
    // Under torchrun the agent already serves the store at MASTER_PORT, and says so.
    const char* agent_store = std::getenv("TORCHELASTIC_USE_AGENT_STORE");
    options.isServer = env.rank == 0 && !(agent_store != nullptr && std::string(agent_store) == "True");
    options.numWorkers = static_cast<std::size_t>(env.world_size);
    options.waitWorkers = true;
    options.timeout = env.timeout;
    impl_->store = c10::make_intrusive<c10d::TCPStore>(env.master_addr, options);
  } catch (const std::exception& e) {
    throw DistributedError(fmt::format("rank {}: cannot meet the {} processes at MASTER_ADDR:MASTER_PORT = {} within {} s "
                                       "(is rank 0 running there, and the port free?): {}",
                                       env.rank, env.world_size, where, seconds, first_line(e)));
  }
  // Every rank states its world size, rank 0 checks every other's and the others check rank 0's: a
  // process started with another one is caught here. A rank reads rank 0's before it writes its
  // own, so rank 0, which serves the store, cannot have stopped at the mismatch before that read.
  const auto mine = std::to_string(env.world_size);
  const auto key_of = [](int rank) { return "qwm/world_size/" + std::to_string(rank); };
  const auto world_size_of = [&](int rank) {
    const auto value = impl_->store->get(key_of(rank));
    return std::string(value.begin(), value.end());
  };
  const auto mismatch = [&](int rank, const std::string& theirs) {
    return DistributedError(fmt::format("rank {} has WORLD_SIZE {} but rank {} has {}: start every process with the same one",
                                        env.rank, mine, rank, theirs));
  };
  try {
    if (env.rank == 0) {
      impl_->store->set(key_of(0), std::vector<uint8_t>(mine.begin(), mine.end()));
      for (int r = 1; r < env.world_size; ++r)
        if (const auto theirs = world_size_of(r); theirs != mine) throw mismatch(r, theirs);
    } else {
      const auto masters = world_size_of(0);
      impl_->store->set(key_of(env.rank), std::vector<uint8_t>(mine.begin(), mine.end()));
      if (masters != mine) throw mismatch(0, masters);
    }
    auto options = c10d::ProcessGroupGloo::Options::create(env.timeout);
    // As torch.distributed: GLOO_SOCKET_IFNAME picks the interface; a loopback master keeps
    // everything on loopback; else the address this host's name resolves to.
    const char* interface = std::getenv("GLOO_SOCKET_IFNAME");
    const bool loopback = env.master_addr == "localhost" || env.master_addr.rfind("127.", 0) == 0;
    options->devices.push_back(interface != nullptr && *interface != '\0'
                                   ? c10d::ProcessGroupGloo::createDeviceForInterface(interface)
                               : loopback ? c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1")
                                          : c10d::ProcessGroupGloo::createDefaultDevice());
    impl_->gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, env.rank, env.world_size, options);
  } catch (const DistributedError&) {
    throw;
  } catch (const std::exception& e) {
    throw DistributedError(fmt::format("rank {}: the {} processes did not all arrive within {} s: {}", env.rank,
                                       env.world_size, seconds, first_line(e)));
  }
}

ProcessGroup::~ProcessGroup() = default;

namespace {

// Starts a collective and waits for it; a failure (in the call or in the wait: Gloo reports a dead
// peer as an I/O error, a slow one as a timeout) becomes a DistributedError.
template <typename Start>
void collective(const char* what, int rank, Start start) {
  try {
    start()->wait();
  } catch (const std::exception& e) {
    throw DistributedError(fmt::format("rank {}: {} failed (a peer stopped, or took longer than QWM_DIST_TIMEOUT_S): {}",
                                       rank, what, first_line(e)));
  }
}

// The tensors as one flat buffer, and back.
torch::Tensor flatten(const std::vector<torch::Tensor>& tensors) {
  std::vector<torch::Tensor> parts;
  for (const auto& t : tensors) parts.push_back(t.reshape({-1}));
  return torch::cat(parts);
}
void unflatten(const torch::Tensor& buffer, const std::vector<torch::Tensor>& tensors) {
  torch::NoGradGuard no_grad;  // the tensors may be parameters
  int64_t offset = 0;
  for (const auto& t : tensors) {
    t.copy_(buffer.narrow(0, offset, t.numel()).view_as(t));
    offset += t.numel();
  }
}

// The tensors as one flat buffer where the backend reads it: Gloo takes CPU tensors, so a CUDA
// buffer goes through the CPU unless NCCL is built in (QWM_WITH_NCCL, docs/distributed.md).
torch::Tensor where_backend_reads(torch::Tensor buffer) {
#if !defined(QWM_WITH_NCCL)
  if (buffer.is_cuda()) return buffer.cpu();
#endif
  return buffer;
}
torch::Tensor flat_buffer(const std::vector<torch::Tensor>& tensors) { return where_backend_reads(flatten(tensors)); }

}  // namespace

#if defined(QWM_WITH_NCCL)
// NCCL for CUDA tensors, made the first time one is reduced, so a CUDA build that trains on the CPU
// never needs a GPU.
c10d::ProcessGroup& ProcessGroup::backend_for(const torch::Tensor& buffer) {
  if (!buffer.is_cuda()) return *impl_->gloo;
  if (!impl_->nccl)
    impl_->nccl = c10::make_intrusive<c10d::ProcessGroupNCCL>(impl_->store, env_.rank, env_.world_size);
  return *impl_->nccl;
}
#else
c10d::ProcessGroup& ProcessGroup::backend_for(const torch::Tensor&) { return *impl_->gloo; }
#endif

void ProcessGroup::all_reduce_mean(const std::vector<torch::Tensor>& tensors) {
  if (tensors.empty()) return;
  std::vector<torch::Tensor> buffer{flat_buffer(tensors)};
  collective("an all-reduce", env_.rank, [&] { return backend_for(buffer[0]).allreduce(buffer); });
  unflatten(buffer[0].div_(env_.world_size), tensors);
}

void ProcessGroup::broadcast(const std::vector<torch::Tensor>& tensors, int root) {
  if (tensors.empty()) return;
  std::vector<torch::Tensor> buffer{flat_buffer(tensors)};
  c10d::BroadcastOptions options;
  options.rootRank = root;
  collective("a broadcast", env_.rank, [&] { return backend_for(buffer[0]).broadcast(buffer, options); });
  unflatten(buffer[0], tensors);
}

std::function<void()> ProcessGroup::start_all_reduce_sum(torch::Tensor buffer) {
  std::vector<torch::Tensor> buffers{where_backend_reads(buffer)};
  c10::intrusive_ptr<c10d::Work> work;
  try {
    work = backend_for(buffers[0]).allreduce(buffers);
  } catch (const std::exception& e) {
    throw DistributedError(fmt::format("rank {}: an all-reduce failed to start: {}", env_.rank, first_line(e)));
  }
  return [this, work, buffers, buffer]() mutable {
    collective("an all-reduce", env_.rank, [&] { return work; });
    if (!buffers[0].is_same(buffer)) buffer.copy_(buffers[0]);  // it went through the CPU
  };
}

void ProcessGroup::barrier() {
  collective("a barrier", env_.rank, [&] { return impl_->gloo->barrier(); });
}

void ProcessGroup::send(const torch::Tensor& tensor, int to) {
  std::vector<torch::Tensor> buffer{tensor};
  collective("a send", env_.rank, [&] { return impl_->gloo->send(buffer, to, 0); });
}

void ProcessGroup::receive(torch::Tensor& tensor, int from) {
  std::vector<torch::Tensor> buffer{tensor};
  collective("a receive", env_.rank, [&] { return impl_->gloo->recv(buffer, from, 0); });
}

std::unique_ptr<ProcessGroup> join_process_group_from_environment(int default_timeout_s) {
  const auto env = distributed_env_from_environment(default_timeout_s);
  if (!env.distributed()) return nullptr;
  return std::make_unique<ProcessGroup>(env);
}

}  // namespace qwm
