// contrastive/association: views linked only through the tokens two views share, and token labels by majority.
#include "contrastive/association.h"

#include <gtest/gtest.h>

namespace mvhr::contrastive {
namespace {

TEST(LinkBySharedTokens, LinksViewsOnlyThroughSharedTokens) {
  // 3 views; person A is id 5 in view 0, 9 in view 1, 2 in view 2; person B is 6, 8, 3.
  std::vector<std::vector<int>> tv;
  for (int k = 0; k < 10; ++k) tv.push_back({5, 9, 0});  // A's tokens seen in views 0 and 1
  for (int k = 0; k < 10; ++k) tv.push_back({6, 8, 0});  // B's tokens seen in views 0 and 1
  for (int k = 0; k < 3; ++k) tv.push_back({0, 9, 2});   // A between views 1 and 2
  tv.push_back({6, 9, 0});                               // one stray token: outvoted by the Hungarian matching
  const std::vector<std::map<int, int>> g = link_by_shared_tokens(tv);
  ASSERT_EQ(g.size(), 3u);
  EXPECT_EQ(g[0].at(5), g[1].at(9));
  EXPECT_EQ(g[1].at(9), g[2].at(2));
  EXPECT_EQ(g[0].at(6), g[1].at(8));
  EXPECT_NE(g[0].at(5), g[0].at(6));
  // Without shared tokens nothing links: each view keeps its own ids.
  const std::vector<std::map<int, int>> apart = link_by_shared_tokens({{5, 0}, {0, 9}});
  EXPECT_NE(apart[0].at(5), apart[1].at(9));
  EXPECT_TRUE(link_by_shared_tokens({}).empty());
}

TEST(VoteTokenLabels, MajorityOfTheLinkedIdsRenumberedInOrderOfAppearance) {
  // 2 views: view 0 ids 5, 6 → globals 7, 3; view 1 id 9 → 3, id 4 unlinked (absent), id 8 → −1 (no vote).
  const std::vector<std::map<int, int>> global = {{{5, 7}, {6, 3}}, {{9, 3}, {8, -1}}};
  const std::vector<std::vector<int>> tv = {
      {6, 9},  // both 3 → first label: 1
      {5, 9},  // 7 vs 3, one each: the smaller global id (3) → 1
      {5, 0},  // 7 → 2
      {0, 4},  // unlinked → 0
      {0, 8},  // negative global → 0
      {0, 0},  // unseen → 0
  };
  EXPECT_EQ(vote_token_labels(tv, global), (std::vector<std::int32_t>{1, 1, 2, 0, 0, 0}));
}

TEST(VoteTokenLabels, ComposesWithTheLinks) {
  std::vector<std::vector<int>> tv;
  for (int k = 0; k < 4; ++k) tv.push_back({5, 9});
  for (int k = 0; k < 4; ++k) tv.push_back({6, 8});
  tv.push_back({0, 0});
  const std::vector<std::int32_t> l = vote_token_labels(tv, link_by_shared_tokens(tv));
  EXPECT_EQ(l, (std::vector<std::int32_t>{1, 1, 1, 1, 2, 2, 2, 2, 0}));
}

}  // namespace
}  // namespace mvhr::contrastive
