// Gradient checker: compares a tape's reverse-mode gradients with central finite differences in double.
// Public so every module's tests (ops, custom ops, the rasterizer, LBS) use the same harness.
#pragma once

#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "autodiff/tape.h"

namespace mvhr::ad {

struct GradCheckOptions {
  double eps = 1e-6;   // central-difference step; truncation error O(eps²), cancellation O(1e-16/eps)
  double rtol = 1e-6;  // per element: |analytic − numeric| ≤ atol + rtol·max(|analytic|, |numeric|)
  double atol = 1e-8;
  std::uint64_t seed = 7;  // for the random output weights
  // Inputs whose gradients are not checked (e.g. integer-valued or piecewise-constant ones).
  std::vector<int> skip_inputs;
};

struct GradCheckResult {
  bool ok = true;
  double max_abs_error = 0;  // over all checked elements
  double max_rel_error = 0;  // |a − n| / max(|a|, |n|, 1e-12)
  int checked = 0;
  std::string report;  // the worst elements, "input 0 [3]: analytic 0.5 numeric 0.49"
};

using GradCheckFn = std::function<Vard(Taped& tape, std::span<const Vard> inputs)>;

// Builds fn on fresh tapes, reduces its output with fixed random weights w (L = Σ w ⊙ out) and compares
// dL/d(input) from backward() with (L(x + eps) − L(x − eps)) / 2eps for every element of every input. The
// analytic pass records fn twice on the same inputs (and halves), so both the assigning and the accumulating
// branch of each VJP are checked.
GradCheckResult check_gradients(const GradCheckFn& fn, std::vector<Tensord> inputs,
                                const GradCheckOptions& options = {});

// Random inputs: uniform in [lo, hi], optionally kept at least `margin` away from given kinks (e.g. 0 for relu).
Tensord random_tensor(const Shape& shape, std::uint64_t seed, double lo = -1, double hi = 1,
                      std::span<const double> kinks = {}, double margin = 0.05);

}  // namespace mvhr::ad
