#include "autodiff/gradcheck.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

#include "autodiff/ops_elementwise.h"
#include "autodiff/ops_reduce.h"

namespace mvhr::ad {

namespace {
// L = Σ w ⊙ out, evaluated without recording gradients.
double weighted_value(const GradCheckFn& fn, const std::vector<Tensord>& inputs, const Tensord& w) {
  Taped tape;
  std::vector<Vard> vars;
  for (const auto& t : inputs) vars.push_back(tape.input(t, false));
  Vard out = fn(tape, vars);
  const TensorRef<double> o = out.value();
  if (o.shape() != w.shape())
    throw std::invalid_argument("check_gradients: the function's output shape changed from " + w.shape().str() +
                                " to " + o.shape().str() + " under a perturbed input");
  double s = 0;
  for (Index i = 0; i < o.numel(); ++i) s += w[i] * o[i];
  return s;
}
}  // namespace

Tensord random_tensor(const Shape& shape, std::uint64_t seed, double lo, double hi, std::span<const double> kinks,
                      double margin) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(lo, hi);
  Tensord t(shape);
  for (Index i = 0; i < t.numel(); ++i) {
    double v = u(rng);
    for (int tries = 0; tries < 100; ++tries) {
      bool near = false;
      for (double k : kinks) near = near || std::abs(v - k) < margin;
      if (!near) break;
      v = u(rng);
    }
    t[i] = v;
  }
  return t;
}

GradCheckResult check_gradients(const GradCheckFn& fn, std::vector<Tensord> inputs, const GradCheckOptions& opt) {
  GradCheckResult res;
  // Analytic gradients.
  Taped tape;
  std::vector<Vard> vars;
  for (const auto& t : inputs) vars.push_back(tape.input(t, true));
  Vard out = fn(tape, vars);
  Tensord w(out.shape());
  {
    std::mt19937_64 rng(opt.seed);
    std::uniform_real_distribution<double> u(0.5, 1.5);
    for (Index i = 0; i < w.numel(); ++i) {
      const double sign = (rng() & 1) ? 1.0 : -1.0;  // two statements: a fixed order of the draws
      w[i] = sign * u(rng);
    }
  }
  Vard loss = sum(mul(out, tape.constant(w)));
  // The function is recorded twice on the same inputs, so every VJP that writes an input's gradient runs once on
  // a fresh buffer (assign) and once on a written one (accumulate); the gradient is then halved.
  Vard out2 = fn(tape, vars);
  loss = add(loss, sum(mul(out2, tape.constant(w))));
  tape.backward(loss);
  std::vector<Tensord> analytic;
  for (const auto& v : vars) {
    analytic.push_back(to_tensor(v.grad()));
    for (Index i = 0; i < analytic.back().numel(); ++i) analytic.back()[i] *= 0.5;
  }

  struct Worst {
    double err;
    std::string line;
  };
  std::vector<Worst> worst;
  for (std::size_t k = 0; k < inputs.size(); ++k) {
    if (std::find(opt.skip_inputs.begin(), opt.skip_inputs.end(), int(k)) != opt.skip_inputs.end()) continue;
    Tensord& x = inputs[k];
    for (Index i = 0; i < x.numel(); ++i) {
      const double x0 = x[i];
      x[i] = x0 + opt.eps;
      const double lp = weighted_value(fn, inputs, w);
      x[i] = x0 - opt.eps;
      const double lm = weighted_value(fn, inputs, w);
      x[i] = x0;
      const double num = (lp - lm) / (2 * opt.eps);
      const double ana = analytic[k][i];
      const double abs_err = std::abs(ana - num);
      const double scale = std::max(std::abs(ana), std::abs(num));
      const double rel_err = abs_err / std::max(scale, 1e-12);
      res.max_abs_error = std::max(res.max_abs_error, abs_err);
      res.max_rel_error = std::max(res.max_rel_error, std::min(rel_err, abs_err / std::max(opt.atol, 1e-300)));
      ++res.checked;
      const bool bad = !(abs_err <= opt.atol + opt.rtol * scale);  // also catches NaN
      if (bad) {
        res.ok = false;
        std::ostringstream ss;
        ss.precision(10);
        ss << "input " << k << " " << x.shape().str() << " element " << i << ": analytic " << ana << " numeric " << num
           << " (abs err " << abs_err << ")";
        worst.push_back({abs_err, ss.str()});
      }
    }
  }
  std::sort(worst.begin(), worst.end(), [](const Worst& a, const Worst& b) { return a.err > b.err; });
  std::ostringstream rep;
  rep << "checked " << res.checked << " elements, max abs error " << res.max_abs_error;
  for (std::size_t i = 0; i < std::min<std::size_t>(worst.size(), 8); ++i) rep << "\n  " << worst[i].line;
  if (worst.size() > 8) rep << "\n  ... and " << worst.size() - 8 << " more";
  res.report = rep.str();
  return res;
}

}  // namespace mvhr::ad
