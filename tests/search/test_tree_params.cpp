#include <gtest/gtest.h>

#include <stdexcept>
#include <string>

#include "search/tree_params.h"

namespace qwm::search {
namespace {

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(SearchParams, DefaultsAreThePaperTable) {
  const SearchParams p;
  EXPECT_EQ(p.n, 8);
  EXPECT_EQ(p.k, 8);
  EXPECT_EQ(p.depth, 4);
  EXPECT_EQ(p.beam, 1);
  EXPECT_EQ(p.n_leaf, 8);
  EXPECT_DOUBLE_EQ(p.lambda, 0.1);
  EXPECT_EQ(to_string(p.agg_node), "max");
  EXPECT_EQ(to_string(p.agg_leaf), "mean");
  EXPECT_EQ(to_string(p.agg_branch), "max");
  EXPECT_EQ(p.combine, Combine::Sum);
  EXPECT_DOUBLE_EQ(p.alpha, 0.5);
  EXPECT_EQ(to_string(p.select), "argmax");
  EXPECT_NO_THROW(p.validate());
}

TEST(SearchParams, AggregationRoundTrip) {
  for (const std::string text :
       {"max", "mean", "min", "softmax(2.5)", "logsumexp(4)", "softmax(-1)", "softmax(0)",
        "logsumexp(0.125)"}) {
    EXPECT_EQ(to_string(parse_aggregation(text)), text);
  }
  const auto a = parse_aggregation(" SoftMax( 0.3 ) ");
  EXPECT_EQ(a.kind, Aggregation::Kind::Softmax);
  EXPECT_DOUBLE_EQ(a.beta, 0.3);
  EXPECT_DOUBLE_EQ(parse_aggregation(to_string(Aggregation::softmax(0.1 + 0.2))).beta, 0.1 + 0.2);
}

TEST(SearchParams, UnknownAggregationListsTheValidForms) {
  for (const std::string bad :
       {"maximum", "", "softmax", "softmax()", "softmax(x)", "logsumexp(0)", "softmax(nan)",
        "softmax(1"}) {
    const auto message = error_of([&] { parse_aggregation(bad); });
    EXPECT_NE(message.find("'" + bad + "'"), std::string::npos) << message;
    EXPECT_NE(message.find("logsumexp(beta)"), std::string::npos) << message;
  }
}

TEST(SearchParams, CombineAndSelectParse) {
  for (auto c : {Combine::Sum, Combine::Mean, Combine::Weighted}) {
    EXPECT_EQ(parse_combine(to_string(c)), c);
  }
  EXPECT_NE(error_of([] { parse_combine("product"); }).find("sum, mean, weighted"),
            std::string::npos);
  EXPECT_EQ(parse_select("argmax").kind, Selection::Kind::Argmax);
  const auto s = parse_select("softmax(0.5)");
  EXPECT_EQ(s.kind, Selection::Kind::Softmax);
  EXPECT_DOUBLE_EQ(s.temperature, 0.5);
  EXPECT_EQ(to_string(s), "softmax(0.5)");
  EXPECT_NE(error_of([] { parse_select("softmax(0)"); }).find("argmax, softmax(temperature)"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_select("greedy"); }).find("'greedy'"), std::string::npos);
}

TEST(SearchParams, ValidateNamesTheFieldAndValue) {
  auto message_for = [](auto&& edit) {
    SearchParams p;
    edit(p);
    return error_of([&] { p.validate(); });
  };
  EXPECT_NE(message_for([](SearchParams& p) { p.n = 0; }).find("search.n = 0"), std::string::npos);
  EXPECT_NE(message_for([](SearchParams& p) { p.k = -2; }).find("search.k = -2"),
            std::string::npos);
  EXPECT_NE(message_for([](SearchParams& p) { p.depth = -1; }).find("search.depth = -1"),
            std::string::npos);
  EXPECT_NE(message_for([](SearchParams& p) { p.beam = -1; }).find("search.beam = -1"),
            std::string::npos);
  EXPECT_NE(message_for([](SearchParams& p) { p.n_leaf = 0; }).find("search.n_leaf = 0"),
            std::string::npos);
  EXPECT_NE(message_for([](SearchParams& p) { p.lambda = -0.5; }).find("search.lambda = -0.5"),
            std::string::npos);
  EXPECT_NE(message_for([](SearchParams& p) { p.alpha = 1.5; }).find("search.alpha = 1.5"),
            std::string::npos);
  EXPECT_NE(message_for([](SearchParams& p) { p.agg_leaf = Aggregation::logsumexp(0); })
                .find("search.agg_leaf"),
            std::string::npos);
  EXPECT_NE(message_for([](SearchParams& p) { p.select = Selection::softmax(-1); })
                .find("search.select"),
            std::string::npos);
  EXPECT_EQ(message_for([](SearchParams& p) { p.depth = 0; }), "");  // best-of-N is valid
}

}  // namespace
}  // namespace qwm::search
