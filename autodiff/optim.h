// Optimisers (Adam/AdamW, SGD with momentum), gradient clipping by global norm, and learning-rate schedules.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "autodiff/parameter.h"

namespace mvhr::ad {

// Base class: a list of parameters and named per-parameter state tensors (for checkpoints).
template <class T>
class Optimizer {
 public:
  virtual ~Optimizer() = default;
  // One update with learning rate `lr` (from the schedule). Frozen parameters (requires_grad false) are skipped.
  virtual void step(double lr) = 0;
  virtual std::string name() const = 0;
  void zero_grad();
  std::int64_t steps_taken() const { return steps_; }
  void set_steps_taken(std::int64_t s) { steps_ = s; }
  // ("<param>/<state>", tensor) for every state tensor, e.g. "mlp.layers.0.weight/exp_avg".
  std::vector<std::pair<std::string, Tensor<T>*>> state_tensors();
  const std::vector<Parameter<T>*>& params() const { return params_; }

 protected:
  explicit Optimizer(std::vector<Parameter<T>*> params);
  std::vector<Parameter<T>*> params_;
  std::vector<std::string> state_names_;       // per slot kind, e.g. {"exp_avg", "exp_avg_sq"}
  std::vector<std::vector<Tensor<T>>> state_;  // [kind][param]
  std::int64_t steps_ = 0;
};

struct AdamOptions {
  double beta1 = 0.9, beta2 = 0.999, eps = 1e-8;
  double weight_decay = 0;  // L2 added to the gradient (Adam) or decoupled (AdamW)
  bool decoupled = false;   // true: AdamW
  std::string validate() const;
};

// Adam with bias correction (Kingma & Ba): m ← β1 m + (1−β1) g; v ← β2 v + (1−β2) g²;
// p ← p − lr · (m / (1−β1ᵗ)) / (√(v / (1−β2ᵗ)) + eps). AdamW first scales p by (1 − lr·wd).
template <class T>
class Adam final : public Optimizer<T> {
 public:
  Adam(std::vector<Parameter<T>*> params, const AdamOptions& options = {});
  void step(double lr) override;
  std::string name() const override { return options_.decoupled ? "adamw" : "adam"; }

 private:
  AdamOptions options_;
};

struct SgdOptions {
  double momentum = 0, dampening = 0, weight_decay = 0;
  bool nesterov = false;
  std::string validate() const;
};

// SGD as PyTorch: g ← g + wd·p; b ← μ b + (1 − dampening) g (b = g at the first step); g ← nesterov ? g + μ b : b;
// p ← p − lr·g.
template <class T>
class Sgd final : public Optimizer<T> {
 public:
  Sgd(std::vector<Parameter<T>*> params, const SgdOptions& options = {});
  void step(double lr) override;
  std::string name() const override { return "sgd"; }

 private:
  SgdOptions options_;
};

// Scales every gradient by min(1, max_norm / ‖g‖) where ‖g‖ is the global L2 norm over all trainable
// parameters; returns ‖g‖ before clipping (accumulated in double, in parameter order: deterministic).
// A non-finite norm is returned as is and the gradients are left untouched, so the caller can stop.
template <class T>
double clip_grad_norm(const std::vector<Parameter<T>*>& params, double max_norm);

enum class ScheduleKind : std::uint8_t { kConstant, kStep, kCosine };
std::string to_string(ScheduleKind k);
ScheduleKind schedule_from_string(const std::string& s);  // constant|step|cosine

// lr(step) for step = 0, 1, ...: linear warm-up from 0 over warmup_steps, then
// constant: base; step: base·gamma^⌊(step−warmup)/step_size⌋; cosine: min + ½(base−min)(1 + cos(π·p)),
// p = (step − warmup)/(total − warmup) clamped to [0, 1]. Stateless: a resumed run only needs the step.
struct LrSchedule {
  ScheduleKind kind = ScheduleKind::kConstant;
  double base_lr = 1e-3;
  std::int64_t warmup_steps = 0;
  std::int64_t step_size = 1000;  // kStep
  double gamma = 0.1;             // kStep
  std::int64_t total_steps = 0;   // kCosine
  double min_lr = 0;              // kCosine
  double at(std::int64_t step) const;
  std::string validate() const;
};

}  // namespace mvhr::ad
