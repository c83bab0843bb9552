// Tape: records tensor ops for reverse-mode differentiation; Var is a handle to one recorded value.
//
// Usage (one training step):
//   tape.reset();                                   // forget last step, keep its memory
//   Var x = tape.constant(batch);                   // inputs: borrowed, no gradient
//   Var w = tape.param(weight);                     // parameters: gradient accumulated into weight.grad
//   Var loss = mse_loss(linear(x, w, {}), target);
//   tape.backward(loss);                            // fills weight.grad (+=)
// Values and gradients of non-parameter Vars live in the tape's arena and are valid until the next reset().
// After the first few steps of a fixed graph the tape makes no system allocation (see Arena).
#pragma once

#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "autodiff/arena.h"
#include "autodiff/parameter.h"
#include "autodiff/tensor.h"

namespace mvhr::ad {

template <class T>
class Tape;

// The typed saved context of one recorded op: holds exactly what its VJP needs (input ids, borrowed values,
// small scalars). Allocated in the tape's arena; destroyed at reset().
template <class T>
class BackwardCtx {
 public:
  virtual ~BackwardCtx() = default;
  // Adds dL/d(input) for every input that requires a gradient, given dL/d(output) = tape.grad(out).
  virtual void backward(Tape<T>& tape, int out) = 0;
  virtual const char* name() const = 0;
};

// A gradient buffer handed to a VJP. When `fresh`, the buffer holds garbage and the VJP must assign every
// element (=); otherwise it must accumulate (+=). Use Tape::grad_acc for the simple zero-then-add form.
template <class T>
struct GradSlot {
  TensorRef<T> ref;
  bool fresh = false;
  explicit operator bool() const { return !ref.empty(); }
};

template <class T>
class Var {
 public:
  Var() = default;
  Var(Tape<T>* tape, int id, std::uint32_t generation) : tape_(tape), id_(id), generation_(generation) {}

  bool valid() const { return tape_ != nullptr; }
  Tape<T>* tape() const { return tape_; }
  int id() const { return id_; }
  std::uint32_t generation() const { return generation_; }
  TensorRef<T> value() const;
  const Shape& shape() const;
  bool requires_grad() const;
  T item() const;             // the single value of a [1] tensor
  TensorRef<T> grad() const;  // dL/dthis after backward (zeros when the loss does not depend on it)

 private:
  Tape<T>* tape_ = nullptr;
  int id_ = -1;
  std::uint32_t generation_ = 0;
};

template <class T>
class Tape {
 public:
  Tape() = default;
  Tape(const Tape&) = delete;
  Tape& operator=(const Tape&) = delete;
  ~Tape() { destroy_contexts(); }

  // ---- leaves -------------------------------------------------------------------------------------------------
  // A borrowed input without gradient. The data must stay alive and unchanged until reset().
  Var<T> constant(const Tensor<T>& t) { return constant(t.ref()); }
  Var<T> constant(Tensor<T>&&) = delete;  // would dangle: use constant_copy for temporaries
  Var<T> constant(TensorRef<T> t);
  // A copy of `t` in the arena, without gradient (for temporaries that do not outlive the caller).
  Var<T> constant_copy(TensorRef<T> t);
  Var<T> scalar(T v);
  // A borrowed input whose gradient is kept in the arena (read it with Var::grad()). Used by the gradient checker.
  Var<T> input(const Tensor<T>& t, bool requires_grad = true);
  Var<T> input(Tensor<T>&&, bool = true) = delete;  // would dangle
  // A parameter: borrowed value; the gradient is accumulated into p.grad when p.requires_grad.
  Var<T> param(Parameter<T>& p);

  // ---- backward -------------------------------------------------------------------------------------------------
  // Runs the tape in reverse from `loss` ([1]); accumulates into parameter gradients. Once per reset().
  void backward(const Var<T>& loss);
  // Forgets every recorded op and value; keeps the memory for the next step.
  void reset();

  // ---- grad mode ----------------------------------------------------------------------------------------------
  class NoGradGuard {
   public:
    explicit NoGradGuard(Tape& t) : tape_(t), prev_(t.grad_enabled_) { t.grad_enabled_ = false; }
    ~NoGradGuard() { tape_.grad_enabled_ = prev_; }
    NoGradGuard(const NoGradGuard&) = delete;
    NoGradGuard& operator=(const NoGradGuard&) = delete;

   private:
    Tape& tape_;
    bool prev_;
  };
  // While the returned guard lives, ops compute values but record no backward context.
  [[nodiscard]] NoGradGuard no_grad() { return NoGradGuard(*this); }
  bool grad_enabled() const { return grad_enabled_; }

  // ---- API for op implementations (see docs/autodiff.md) ------------------------------------------------------
  // Uninitialised / zeroed value memory in the arena.
  TensorRef<T> alloc(const Shape& s) { return {static_cast<T*>(arena_.allocate(sizeof(T) * s.numel())), s}; }
  TensorRef<T> alloc_zero(const Shape& s);
  // Arena copy of an index array (for saved contexts).
  std::span<const std::int32_t> copy_indices(std::span<const std::int32_t> idx);
  // Records an op's output. When grad mode is on and any input requires a gradient, constructs Ctx(args...) in
  // the arena as the op's backward context; otherwise records a value-only node.
  template <class Ctx, class... Args>
  Var<T> record(TensorRef<T> value, std::initializer_list<const Var<T>*> inputs, Args&&... args);
  // Same, for ops whose inputs come as a list (concat).
  template <class Ctx, class... Args>
  Var<T> record_n(TensorRef<T> value, std::span<const Var<T>> inputs, Args&&... args);

  const Shape& shape(int id) const { return nodes_[std::size_t(id)].value.shape(); }
  TensorRef<T> value(int id) const { return nodes_[std::size_t(id)].value; }
  bool requires_grad(int id) const { return nodes_[std::size_t(id)].requires_grad; }
  // dL/d(node) as written so far; empty when nothing was written (the gradient is zero).
  TensorRef<T> grad(int id) const;
  // The gradient buffer of node `id` for a VJP to write; empty when the node needs no gradient.
  GradSlot<T> grad_slot(int id);
  // The gradient buffer zero-initialised when fresh: always accumulate (+=). Empty when not needed.
  TensorRef<T> grad_acc(int id);

  // Checks that `v` belongs to this tape and to the current step (not a stale Var from before reset()).
  void check(const Var<T>& v, const char* op) const;
  std::size_t num_nodes() const { return nodes_.size(); }
  const Arena& arena() const { return arena_; }
  std::uint32_t generation() const { return generation_; }

 private:
  struct Node {
    TensorRef<T> value;
    T* grad = nullptr;              // null until a VJP writes it (= zero gradient)
    BackwardCtx<T>* ctx = nullptr;  // null for leaves and value-only nodes
    bool requires_grad = false;
    bool external_grad = false;  // grad points into a Parameter (always accumulate)
    bool grad_fresh = false;     // grad allocated but not yet written
  };
  Var<T> push(TensorRef<T> value, bool requires_grad, BackwardCtx<T>* ctx);
  template <class Ctx, class... Args>
  BackwardCtx<T>* make_ctx(Args&&... args);
  void destroy_contexts();

  Arena arena_;
  std::vector<Node> nodes_;
  std::vector<BackwardCtx<T>*> contexts_;
  bool grad_enabled_ = true;
  bool backward_done_ = false;
  std::uint32_t generation_ = 1;
};

// ---- template implementation ---------------------------------------------------------------------------------

template <class T>
template <class Ctx, class... Args>
BackwardCtx<T>* Tape<T>::make_ctx(Args&&... args) {
  static_assert(std::is_base_of_v<BackwardCtx<T>, Ctx>, "Ctx must derive from BackwardCtx<T>");
  static_assert(alignof(Ctx) <= Arena::kAlign, "Ctx alignment too large for the arena");
  void* mem = arena_.allocate(sizeof(Ctx));
  auto* ctx = new (mem) Ctx(std::forward<Args>(args)...);
  contexts_.push_back(ctx);
  return ctx;
}

template <class T>
template <class Ctx, class... Args>
Var<T> Tape<T>::record(TensorRef<T> value, std::initializer_list<const Var<T>*> inputs, Args&&... args) {
  bool rg = false;
  if (grad_enabled_)
    for (const Var<T>* v : inputs) rg = rg || nodes_[std::size_t(v->id())].requires_grad;
  BackwardCtx<T>* ctx = rg ? make_ctx<Ctx>(std::forward<Args>(args)...) : nullptr;
  return push(value, rg, ctx);
}

template <class T>
template <class Ctx, class... Args>
Var<T> Tape<T>::record_n(TensorRef<T> value, std::span<const Var<T>> inputs, Args&&... args) {
  bool rg = false;
  if (grad_enabled_)
    for (const Var<T>& v : inputs) rg = rg || nodes_[std::size_t(v.id())].requires_grad;
  BackwardCtx<T>* ctx = rg ? make_ctx<Ctx>(std::forward<Args>(args)...) : nullptr;
  return push(value, rg, ctx);
}

template <class T>
TensorRef<T> Var<T>::value() const {
  if (!tape_) throw std::invalid_argument("Var::value: variable is empty (default-constructed Var)");
  tape_->check(*this, "Var::value");
  return tape_->value(id_);
}
template <class T>
const Shape& Var<T>::shape() const {
  if (!tape_) throw std::invalid_argument("Var::shape: variable is empty (default-constructed Var)");
  tape_->check(*this, "Var::shape");
  return tape_->shape(id_);
}
template <class T>
bool Var<T>::requires_grad() const {
  if (!tape_) throw std::invalid_argument("Var::requires_grad: variable is empty (default-constructed Var)");
  tape_->check(*this, "Var::requires_grad");
  return tape_->requires_grad(id_);
}

extern template class Tape<float>;
extern template class Tape<double>;
extern template class Var<float>;
extern template class Var<double>;

using Tapef = Tape<float>;
using Taped = Tape<double>;
using Varf = Var<float>;
using Vard = Var<double>;

}  // namespace mvhr::ad
