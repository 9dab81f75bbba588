// The typed config mechanism: YAML + key=value overrides into plain structs, errors that name the
// key, the value and the nearest valid key, and a dump that loads back to the same values.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>

#include "qwm/config.h"
#include "error_of.h"

namespace qwm::config {
namespace {

enum class Mode { Fast, Careful };

struct CriticSection {
  int64_t ensemble = 10;
  std::vector<int64_t> hidden{256, 256};
  bool layer_norm = true;
  std::string activation = "relu";
  void describe(FieldVisitor& v) {
    v.field("ensemble", ensemble, "number of critics", at_least(1));
    v.field("hidden", hidden, "hidden widths", at_least(1));
    v.field("layer_norm", layer_norm, "LayerNorm after each hidden layer");
    v.field("activation", activation, "activation", std::vector<std::string>{"relu", "silu", "gelu"});
  }
};

struct ToyConfig {
  std::string task = "lift";
  int seed = 0;
  double lambda = 0.1;
  Mode mode = Mode::Fast;
  std::vector<std::string> cameras;
  CriticSection critic;
  void describe(FieldVisitor& v) {
    v.field("task", task, "task name");
    v.field("seed", seed, "random seed", at_least(0));
    v.field("lambda", lambda, "search discount", between(0, 1));
    v.text("mode",
           {[this] { return mode == Mode::Fast ? std::string("fast") : std::string("careful"); },
            [this](const std::string& text) {
              if (text == "fast") mode = Mode::Fast;
              else if (text == "careful") mode = Mode::Careful;
              else throw std::invalid_argument("must be fast or careful");
            }},
           "a field with its own type");
    v.field("cameras", cameras, "camera names");
    v.section("critic", critic, "the critic ensemble");
  }
};

std::string error_of(const std::function<void()>& action) { return qwm::test_util::error_of<ConfigError>(action); }

TEST(Config, DefaultsSurviveAnEmptyConfig) {
  ToyConfig config;
  load_yaml_text(describer(config), "");
  EXPECT_EQ(config.task, "lift");
  EXPECT_EQ(config.critic.ensemble, 10);
}

TEST(Config, YamlThenOverridesInOrder) {
  ToyConfig config;
  load_yaml_text(describer(config), "task: can\ncritic:\n  ensemble: 4\n  hidden: [64]\n",
                 {"critic.ensemble=2", "seed=7", "critic.hidden=[32, 16]", "mode=careful",
                  "cameras=agentview,robot0_eye_in_hand"});
  EXPECT_EQ(config.task, "can");
  EXPECT_EQ(config.seed, 7);
  EXPECT_EQ(config.critic.ensemble, 2);
  EXPECT_EQ(config.critic.hidden, (std::vector<int64_t>{32, 16}));
  EXPECT_EQ(config.mode, Mode::Careful);
  EXPECT_EQ(config.cameras, (std::vector<std::string>{"agentview", "robot0_eye_in_hand"}));
}

TEST(Config, FilesMergeDeeplyLeftToRight) {
  const std::string base = ::testing::TempDir() + "qwm_config_base.yaml";
  const std::string over = ::testing::TempDir() + "qwm_config_over.yaml";
  std::ofstream(base) << "task: square\ncritic:\n  ensemble: 5\n  layer_norm: false\n";
  std::ofstream(over) << "critic:\n  ensemble: 3\n";
  ToyConfig config;
  load(describer(config), {{base, over}, {"lambda=0.5"}});
  EXPECT_EQ(config.task, "square");
  EXPECT_EQ(config.critic.ensemble, 3);      // replaced by the later file
  EXPECT_FALSE(config.critic.layer_norm);    // kept from the earlier file
  EXPECT_DOUBLE_EQ(config.lambda, 0.5);
  std::remove(base.c_str());
  std::remove(over.c_str());
}

TEST(Config, AKeyGivenTwiceInOneMapIsAnError) {
  ToyConfig config;
  const auto message = error_of([&] { load_yaml_text(describer(config), "critic:\n  ensemble: 3\n  ensemble: 4\n"); });
  EXPECT_NE(message.find("key 'critic.ensemble' appears twice"), std::string::npos) << message;
}

TEST(Config, AFolderGivenAsAConfigFileIsAnError) {
  ToyConfig config;
  const auto folder = ::testing::TempDir();
  const auto message = error_of([&] { load(describer(config), {{folder}, {}}); });
  EXPECT_NE(message.find("is a directory"), std::string::npos) << message;
}

TEST(Config, UnknownKeyNamesTheNearestValidKey) {
  ToyConfig config;
  const auto message = error_of([&] { load_yaml_text(describer(config), "", {"critic.ensembel=3"}); });
  EXPECT_NE(message.find("unknown config key 'critic.ensembel'"), std::string::npos) << message;
  EXPECT_NE(message.find("did you mean 'critic.ensemble'"), std::string::npos) << message;
}

TEST(Config, ADroppedSuffixStillFindsTheKey) {
  EXPECT_EQ(nearest_key("critic.hidden", {"critic.hidden_sizes", "critic.layer_norm"}), "critic.hidden_sizes");
  EXPECT_EQ(nearest_key("critic.ensembel", {"critic.ensemble_size", "critic.hidden_sizes"}), "critic.ensemble_size");
  EXPECT_EQ(nearest_key("critic.zzz", {"critic.ensemble_size", "critic.hidden_sizes"}), "");
}

TEST(Config, UnknownSectionSuggestsTheLeafKey) {
  ToyConfig config;
  const auto message = error_of([&] { load_yaml_text(describer(config), "critc:\n  hidden: [1]\n"); });
  EXPECT_NE(message.find("'critc.hidden'"), std::string::npos) << message;
  EXPECT_NE(message.find("did you mean 'critic.hidden'"), std::string::npos) << message;
}

TEST(Config, WrongTypeNamesKeyAndValue) {
  ToyConfig config;
  const auto message = error_of([&] { load_yaml_text(describer(config), "", {"critic.ensemble=ten"}); });
  EXPECT_NE(message.find("'critic.ensemble' = ten must be an integer"), std::string::npos) << message;
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "", {"seed=1.5"}); }).find("integer"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "critic: 3\n"); }).find("is a section"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "", {"critic.hidden=64"}); })
                .find("list of integers"),
            std::string::npos);
}

TEST(Config, OutOfRangeAndBadChoices) {
  ToyConfig config;
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "", {"critic.ensemble=0"}); })
                .find("out of range: must be >= 1"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "", {"lambda=1.5"}); })
                .find("between 0 and 1"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "", {"lambda=.nan"}); }).find("finite"),
            std::string::npos);
  const auto choice = error_of([&] { load_yaml_text(describer(config), "", {"critic.activation=relux"}); });
  EXPECT_NE(choice.find("must be one of relu, silu, gelu (did you mean 'relu'?)"), std::string::npos)
      << choice;
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "", {"mode=slow"}); })
                .find("'mode' = slow must be fast or careful"),
            std::string::npos);
}

TEST(Config, MalformedOverridesAndFiles) {
  ToyConfig config;
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "", {"seed"}); }).find("key=value"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "", {"critic..x=1"}); }).find("not a valid key"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "", {"seed=1", "seed.x=1"}); }).find("'seed' is a value, not a section"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "", {"seed="}); }).find("has no value"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_yaml_text(describer(config), "task: [unclosed\n"); }).find("not valid YAML"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load(describer(config), {{"/nonexistent/qwm.yaml"}, {}}); })
                .find("cannot read config file '/nonexistent/qwm.yaml'"),
            std::string::npos);
}

TEST(Config, DumpLoadsBackToTheSameValues) {
  ToyConfig original;
  load_yaml_text(describer(original), "",
                 {"task=\"123\"", "lambda=0.3", "critic.hidden=[8, 4, 2]", "critic.layer_norm=false",
                  "mode=careful", "cameras=[agentview]"});
  const std::string yaml = dump(describer(original), /*with_comments=*/true);
  ToyConfig reloaded;
  load_yaml_text(describer(reloaded), yaml);
  EXPECT_EQ(reloaded.task, "123");  // a string that looks like a number stays a string
  EXPECT_DOUBLE_EQ(reloaded.lambda, 0.3);
  EXPECT_EQ(reloaded.critic.hidden, original.critic.hidden);
  EXPECT_FALSE(reloaded.critic.layer_norm);
  EXPECT_EQ(reloaded.mode, Mode::Careful);
  EXPECT_EQ(reloaded.cameras, original.cameras);
  EXPECT_EQ(dump(describer(reloaded)), dump(describer(original)));
}

TEST(Config, ListKeysGivesDottedPathsTypesAndDefaults) {
  ToyConfig config;
  const auto keys = list_keys(describer(config));
  ASSERT_EQ(keys.size(), 9u);  // 5 top-level fields and the critic's 4
  EXPECT_EQ(keys[5].key, "critic.ensemble");
  EXPECT_EQ(keys[5].type, "int");
  EXPECT_EQ(keys[5].default_value, "10");
  EXPECT_NE(keys[5].doc.find(">= 1"), std::string::npos);
}

}  // namespace
}  // namespace qwm::config
