// `qwm dataset mask --data F --name K (--demos demo_0,demo_3 | --first N)`: a filter key written
// into an existing demo file, as robomimic's split scripts do (docs/datasets.md "Filter keys").
#include <fmt/format.h>

#include <iostream>
#include <memory>

#include "envs/dataset/hdf5_dataset.h"
#include "tools/command_registry.h"

namespace {

namespace ds = qwm::envs::dataset;

struct MaskOptions {
  std::string data, name;
  std::vector<std::string> demos;
  int first = 0;
  bool replace = false;
};

void run_mask(const MaskOptions& o) {
  std::vector<std::string> demos;
  if (o.first > 0) {
    const ds::DatasetReader reader(o.data);
    const auto& all = reader.demo_names();  // in index order
    if (static_cast<size_t>(o.first) > all.size())
      throw std::invalid_argument(fmt::format("--first {}: '{}' has only {} demos", o.first, o.data, all.size()));
    demos.assign(all.begin(), all.begin() + o.first);
  }
  for (const auto& demo : o.demos) demos.push_back(ds::demo_name_of(demo));
  ds::add_filter_key(o.data, o.name, demos, o.replace);
  std::cout << fmt::format("wrote filter key {} ({} demos) into {}\n", o.name, demos.size(), o.data);
}

qwm::cli::Command dataset_mask_command(
    "dataset mask", "write a filter key (mask/<name>: a list of demos) into a demo file, as robomimic's split scripts do",
    [](CLI::App& cmd) {
      auto o = std::make_shared<MaskOptions>();
      cmd.add_option("--data", o->data, "HDF5 demo file (robomimic or LIBERO layout), changed in place")->required();
      cmd.add_option("--name", o->name, "filter key, e.g. 10_demos")->required();
      auto* demos = cmd.add_option("--demos", o->demos, "demos by name or index, comma-separated (demo_0,demo_3 or 0,3)")
                        ->delimiter(',');
      auto* first = cmd.add_option("--first", o->first, "the file's first N demos in index order")->check(CLI::Range(1, 1 << 30));
      demos->excludes(first);
      cmd.add_flag("--replace", o->replace, "overwrite the filter key if the file has it");
      cmd.callback([o] {
        if (o->demos.empty() && o->first == 0) throw std::invalid_argument("dataset mask: give --demos or --first");
        run_mask(*o);
      });
    });

}  // namespace
