// One name table per enum: to_string, from_string and the list of valid names all come from it.
//
//   enum class Root { kRegressed, kMaps, kMapsUpright, kCount };  // kCount: the number of values, never a value
//   constexpr std::array<EnumName<Root>, 3> enum_table(Root) {
//     return {{{Root::kRegressed, "regressed"}, {Root::kMaps, "maps"}, {Root::kMapsUpright, "maps_upright"}}};
//   }
//
// enum_table is found by argument-dependent lookup, so it sits in the enum's namespace. An enum with a table gets
// `to_string(e)` ("?" outside the table) and `from_string(text, e)` here; config binding and messages use them.
// `enum_table_is_complete<E>()` checks that every value 0..kCount−1 has exactly one name (the tests call it for
// every table, so a value added without a name fails them).
#pragma once

#include <array>
#include <cstddef>
#include <string_view>
#include <type_traits>

namespace mvhr {

template <class E>
struct EnumName {
  E value;
  std::string_view name;
};

template <class E>
concept NamedEnum = std::is_enum_v<E> && requires(E e) {
  enum_table(e);
};

template <NamedEnum E>
constexpr std::string_view to_string(E e) {
  for (const EnumName<E>& n : enum_table(E{}))
    if (n.value == e) return n.name;
  return "?";
}

template <NamedEnum E>
constexpr bool from_string(std::string_view text, E& out) {
  for (const EnumName<E>& n : enum_table(E{}))
    if (n.name == text) {
      out = n.value;
      return true;
    }
  return false;
}

// Every value 0..E::kCount−1 appears exactly once in the table, every name once, and the table holds nothing else.
template <NamedEnum E>
constexpr bool enum_table_is_complete() {
  const auto table = enum_table(E{});
  constexpr auto count = static_cast<std::size_t>(E::kCount);
  if (table.size() != count) return false;
  for (std::size_t i = 0; i < count; ++i) {
    int seen = 0;
    for (const EnumName<E>& n : table) seen += static_cast<std::size_t>(n.value) == i;
    if (seen != 1) return false;
    for (std::size_t j = 0; j < i; ++j)
      if (table[i].name == table[j].name) return false;
  }
  return true;
}

}  // namespace mvhr
