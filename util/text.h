// Text helpers: edit distance and "did you mean" suggestions for messages; Markdown table cells for reports.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace mvhr {

// Levenshtein distance (insert, delete, substitute all cost 1).
std::size_t edit_distance(std::string_view a, std::string_view b);

// The candidate closest to `word` by edit distance, or "" when none is within about a third of its length (not a
// likely typo). Ties go to the earlier candidate. With ignore_case, letters compare case-insensitively.
std::string closest_name(std::string_view word, const std::vector<std::string>& candidates, bool ignore_case = false);

// A Markdown table cell: v · scale in fixed notation with `digits` decimals ("12.3"), or "–" when v is absent.
std::string table_cell(const std::optional<double>& v, double scale = 1, int digits = 1);

}  // namespace mvhr
