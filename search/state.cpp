#include "search/state.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <stdexcept>

namespace qwm::search {

State::State(torch::Tensor tensor) : tensors{std::move(tensor)} {}
State::State(std::vector<torch::Tensor> members) : tensors(std::move(members)) {}

void State::check(int64_t batch_dims) const {
  if (tensors.empty()) throw std::invalid_argument("search State has no tensors");
  for (size_t i = 0; i < tensors.size(); ++i) {
    const auto& t = tensors[i];
    if (!t.defined()) {
      throw std::invalid_argument(fmt::format("search State member {} is undefined", i));
    }
    if (t.dim() < batch_dims) {
      throw std::invalid_argument(fmt::format(
          "search State member {} has {} dims, fewer than the {} batch dims", i, t.dim(),
          batch_dims));
    }
    for (int64_t d = 0; d < batch_dims; ++d) {
      if (t.size(d) != tensors[0].size(d)) {
        throw std::invalid_argument(fmt::format(
            "search State members disagree on batch dim {}: member 0 has {}, member {} has {}", d,
            tensors[0].size(d), i, t.size(d)));
      }
    }
  }
}

int64_t State::batch_size() const {
  check(1);
  return tensors[0].size(0);
}

State State::flatten_batch(int64_t batch_dims) const {
  check(batch_dims);
  State out;
  out.tensors.reserve(tensors.size());
  for (const auto& t : tensors) out.tensors.push_back(t.flatten(0, batch_dims - 1));
  return out;
}

State State::unflatten_batch(at::IntArrayRef sizes) const {
  State out;
  out.tensors.reserve(tensors.size());
  for (const auto& t : tensors) {
    std::vector<int64_t> shape(sizes.begin(), sizes.end());
    shape.insert(shape.end(), t.sizes().begin() + 1, t.sizes().end());
    out.tensors.push_back(t.reshape(shape));
  }
  return out;
}

State State::repeat_interleave(int64_t repeats) const {
  State out;
  out.tensors.reserve(tensors.size());
  for (const auto& t : tensors) {
    // unsqueeze + expand + flatten: one copy, cheaper than torch::repeat_interleave's index path.
    std::vector<int64_t> shape(t.sizes().begin(), t.sizes().end());
    shape.insert(shape.begin() + 1, repeats);
    out.tensors.push_back(t.unsqueeze(1).expand(shape).flatten(0, 1));
  }
  return out;
}

State State::index_select(const torch::Tensor& index) const {
  State out;
  out.tensors.reserve(tensors.size());
  for (const auto& t : tensors) out.tensors.push_back(t.index_select(0, index));
  return out;
}

State State::slice(int64_t start, int64_t end) const {
  State out;
  out.tensors.reserve(tensors.size());
  for (const auto& t : tensors) out.tensors.push_back(t.slice(0, start, end));
  return out;
}

State State::cat(const std::vector<State>& parts) {
  if (parts.empty()) throw std::invalid_argument("State::cat of no parts");
  State out;
  for (size_t m = 0; m < parts[0].size(); ++m) {
    std::vector<torch::Tensor> members;
    for (const auto& p : parts) {
      if (p.size() != parts[0].size()) {
        throw std::invalid_argument("State::cat: parts have different member counts");
      }
      members.push_back(p.tensors[m]);
    }
    out.tensors.push_back(torch::cat(members, 0));
  }
  return out;
}

}  // namespace qwm::search
