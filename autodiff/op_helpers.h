// Helpers for op implementations: tape membership checks and shape-check messages.
#pragma once

#include <stdexcept>
#include <string>

#include "autodiff/tape.h"

namespace mvhr::ad {

// The tape of `x`, after checking the Var is valid and current.
template <class T>
Tape<T>& one_tape(const char* op, const Var<T>& x) {
  if (!x.valid()) throw std::invalid_argument(std::string(op) + ": input is an empty Var");
  x.tape()->check(x, op);
  return *x.tape();
}

// The common tape of all inputs; std::invalid_argument if they come from different tapes.
template <class T, class... Vs>
Tape<T>& same_tape(const char* op, const Var<T>& first, const Vs&... rest) {
  Tape<T>& t = one_tape(op, first);
  ((one_tape(op, rest),
    (rest.tape() != &t ? throw std::invalid_argument(std::string(op) + ": inputs come from different tapes") : void())),
   ...);
  return t;
}

// Throws std::invalid_argument("<op>: <what> must be <expected>, got <shape>").
[[noreturn]] inline void shape_error(const char* op, const char* what, const std::string& expected, const Shape& got) {
  throw std::invalid_argument(std::string(op) + ": " + what + " must be " + expected + ", got " + got.str());
}

}  // namespace mvhr::ad
