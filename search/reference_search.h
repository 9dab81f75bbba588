#pragma once
// A plain recursive search, one node at a time, written for clarity: the tests check TreeSearch
// against it and the benchmark uses it as the baseline. Same parameters, same result type; every
// network call sees a batch of one row. Its scores are exact (double) scalar arithmetic.
#include <ATen/core/Generator.h>

#include "search/tree_search.h"

namespace qwm::search {

class ReferenceSearch {
 public:
  ReferenceSearch(const SearchParams& params, const SearchModels& models);

  SearchResult search(const State& root, at::Generator& generator,
                      const torch::Tensor& anchor = {}) const;

  const SearchParams& params() const { return params_; }

 private:
  SearchParams params_;
  SearchModels models_;
};

}  // namespace qwm::search
