#include "contrastive/association.h"

#include <Eigen/Core>
#include <algorithm>
#include <functional>
#include <numeric>
#include <set>
#include <utility>

#include "util/hungarian.h"

namespace mvhr::contrastive {

using Index = Eigen::Index;

std::vector<std::map<int, int>> link_by_shared_tokens(const std::vector<std::vector<int>>& tv) {
  const std::size_t V = tv.empty() ? 0 : tv[0].size();
  // Nodes (view, id); union-find over matched pairs.
  std::map<std::pair<std::size_t, int>, int> node;
  for (const auto& t : tv)
    for (std::size_t v = 0; v < V; ++v)
      if (t[v] > 0) node.emplace(std::make_pair(v, t[v]), int(node.size()));
  std::vector<int> parent(node.size());
  std::iota(parent.begin(), parent.end(), 0);
  std::function<int(int)> find = [&](int a) {
    return parent[std::size_t(a)] == a ? a : parent[std::size_t(a)] = find(parent[std::size_t(a)]);
  };
  for (std::size_t v = 0; v < V; ++v)
    for (std::size_t w = v + 1; w < V; ++w) {
      std::map<int, std::map<int, int>> shared;  // id in v → id in w → tokens
      for (const auto& t : tv)
        if (t[v] > 0 && t[w] > 0) ++shared[t[v]][t[w]];
      std::vector<int> a, b;
      std::set<int> bs;
      for (const auto& [ia, m] : shared) {
        a.push_back(ia);
        for (const auto& [ib, n] : m) bs.insert(ib);
      }
      b.assign(bs.begin(), bs.end());
      if (a.empty() || b.empty()) continue;
      Eigen::MatrixXd cost = Eigen::MatrixXd::Zero(Index(a.size()), Index(b.size()));
      for (std::size_t i = 0; i < a.size(); ++i)
        for (std::size_t j = 0; j < b.size(); ++j) {
          const auto it = shared[a[i]].find(b[j]);
          cost(Index(i), Index(j)) = -(it != shared[a[i]].end() ? it->second : 0);
        }
      const std::vector<int> match = hungarian(cost);
      for (std::size_t i = 0; i < a.size(); ++i)
        if (match[i] >= 0 && cost(Index(i), match[i]) < 0)
          parent[std::size_t(find(node.at({v, a[i]})))] = find(node.at({w, b[std::size_t(match[i])]}));
    }
  std::vector<std::map<int, int>> out(V);
  for (const auto& [key, n] : node) out[key.first][key.second] = find(n) + 1;
  return out;
}

std::vector<std::int32_t> vote_token_labels(const std::vector<std::vector<int>>& tv,
                                            const std::vector<std::map<int, int>>& global) {
  std::vector<std::int32_t> labels(tv.size(), 0);
  std::map<int, std::int32_t> compact;  // global id → 1..P in order of first appearance
  for (std::size_t t = 0; t < tv.size(); ++t) {
    std::map<int, int> votes;
    for (std::size_t v = 0; v < tv[t].size(); ++v) {
      const int sh = tv[t][v];
      if (sh <= 0) continue;
      const auto it = global[v].find(sh);
      if (it != global[v].end() && it->second >= 0) ++votes[it->second];
    }
    if (votes.empty()) continue;
    const auto best = std::max_element(votes.begin(), votes.end(), [](const auto& a, const auto& b) {
      return a.second < b.second;  // ties: the smaller global id (map order, first maximum)
    });
    auto [it, fresh] = compact.emplace(best->first, std::int32_t(compact.size() + 1));
    labels[t] = it->second;
  }
  return labels;
}

}  // namespace mvhr::contrastive
