// The vocabulary of Options structs — field constraints — without YAML, so any module can declare its options
// once in a `visit` member (the pattern is described in train/config.h, which binds, checks and dumps them).
#pragma once

#include <initializer_list>
#include <string>
#include <string_view>
#include <vector>

#include "util/enum_names.h"

namespace mvhr {

// ---- constraints ------------------------------------------------------------------------------------------------

struct Positive {
  template <class T>
  bool holds(const T& v) const {
    return v > 0;
  }
  std::string describe(std::string_view key) const { return std::string(key) + " > 0"; }
};

struct NonNegative {
  template <class T>
  bool holds(const T& v) const {
    return v >= 0;
  }
  std::string describe(std::string_view key) const { return std::string(key) + " >= 0"; }
};

// lo <= v <= hi by default; lo_open / hi_open make that end strict.
struct InRange {
  double lo;
  double hi;
  bool lo_closed = true;
  bool hi_closed = true;
  template <class T>
  bool holds(const T& v) const {
    const double x = static_cast<double>(v);
    return (lo_closed ? x >= lo : x > lo) && (hi_closed ? x <= hi : x < hi);
  }
  std::string describe(std::string_view key) const;
};

// The value's text (strings as is, enums via to_string, numbers as printed) is one of `choices`.
struct OneOf {
  std::vector<std::string> choices;
  OneOf(std::initializer_list<std::string_view> c) : choices(c.begin(), c.end()) {}
  template <class T>
  bool holds(const T& v) const;  // defined in train/config.h (needs the value-to-text rules)
  std::string describe(std::string_view key) const;
};

// A custom predicate: Satisfies{[](const std::string& s) { return !s.empty(); }, "is not empty"}.
// Message: "Violated constraint: out_dir is not empty".
template <class F>
struct Satisfies {
  F pred;
  std::string_view description;
  template <class T>
  bool holds(const T& v) const {
    return pred(v);
  }
  std::string describe(std::string_view key) const { return std::string(key) + " " + std::string(description); }
};
template <class F>
Satisfies(F, const char*) -> Satisfies<F>;

}  // namespace mvhr
