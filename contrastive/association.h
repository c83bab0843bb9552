// Cross-view association of per-view instance ids through the 3D tokens that see them: views linked pairwise by
// the tokens they share (Hungarian), tokens labelled by the majority of their linked ids. Pure data, no embeddings
// (stage 2's "w/o SCL" baseline: a per-image segmenter's ids lifted onto the tokens).
#pragma once

#include <cstdint>
#include <map>
#include <vector>

namespace mvhr::contrastive {

// token_view_ids [T][V]: per token and view the instance id seen there (> 0; 0 none, each view's ids its own).
// For every pair of views, the ids are matched by the number of tokens they share (Hungarian, maximum sharing;
// pairs sharing none are not linked); linked ids form one global id (union-find). Returns per view: id → global id
// (1-based, one per linked group).
std::vector<std::map<int, int>> link_by_shared_tokens(const std::vector<std::vector<int>>& token_view_ids);

// Token labels from the links: each token takes the global id most of its views' ids map to (ties: the smaller
// global id), renumbered 1..P in order of first appearance over the tokens; 0 when no view of it has a linked id.
// token_view_ids [T][V] as above; global [V] as link_by_shared_tokens returns (ids absent from it, or mapped to
// a negative id, do not vote).
std::vector<std::int32_t> vote_token_labels(const std::vector<std::vector<int>>& token_view_ids,
                                            const std::vector<std::map<int, int>>& global);

}  // namespace mvhr::contrastive
