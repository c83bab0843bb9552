#include "autodiff/tape.h"

#include <algorithm>
#include <cstring>

namespace mvhr::ad {

template <class T>
void Tape<T>::check(const Var<T>& v, const char* op) const {
  if (!v.valid()) throw std::invalid_argument(std::string(op) + ": variable is empty (default-constructed Var)");
  if (v.tape() != this) throw std::invalid_argument(std::string(op) + ": variable belongs to another tape");
  if (v.generation() != generation_)
    throw std::invalid_argument(std::string(op) + ": variable is stale (recorded before the last Tape::reset)");
  MVHR_ASSERT(v.id() >= 0 && std::size_t(v.id()) < nodes_.size());
}

template <class T>
Var<T> Tape<T>::push(TensorRef<T> value, bool requires_grad, BackwardCtx<T>* ctx) {
  Node n;
  n.value = value;
  n.requires_grad = requires_grad;
  n.ctx = ctx;
  nodes_.push_back(n);
  return Var<T>(this, int(nodes_.size() - 1), generation_);
}

template <class T>
Var<T> Tape<T>::constant(TensorRef<T> t) {
  if (t.shape().rank() == 0) throw std::invalid_argument("Tape::constant: tensor has no shape");
  return push(t, false, nullptr);
}

template <class T>
Var<T> Tape<T>::constant_copy(TensorRef<T> t) {
  TensorRef<T> c = alloc(t.shape());
  std::copy_n(t.data(), t.numel(), c.data());
  return push(c, false, nullptr);
}

template <class T>
Var<T> Tape<T>::scalar(T v) {
  TensorRef<T> c = alloc(Shape{1});
  c[0] = v;
  return push(c, false, nullptr);
}

template <class T>
Var<T> Tape<T>::input(const Tensor<T>& t, bool requires_grad) {
  if (t.shape().rank() == 0) throw std::invalid_argument("Tape::input: tensor has no shape");
  return push(t.ref(), requires_grad, nullptr);
}

template <class T>
Var<T> Tape<T>::param(Parameter<T>& p) {
  if (p.grad.shape() != p.value.shape()) p.grad = Tensor<T>(p.value.shape());
  Var<T> v = push(p.value.ref(), p.requires_grad, nullptr);
  Node& n = nodes_.back();
  if (p.requires_grad) {
    n.grad = p.grad.data();
    n.external_grad = true;
  }
  return v;
}

template <class T>
TensorRef<T> Tape<T>::alloc_zero(const Shape& s) {
  TensorRef<T> r = alloc(s);
  std::memset(static_cast<void*>(r.data()), 0, sizeof(T) * std::size_t(s.numel()));
  return r;
}

template <class T>
std::span<const std::int32_t> Tape<T>::copy_indices(std::span<const std::int32_t> idx) {
  auto* p = static_cast<std::int32_t*>(arena_.allocate(sizeof(std::int32_t) * std::max<std::size_t>(idx.size(), 1)));
  std::copy(idx.begin(), idx.end(), p);
  return {p, idx.size()};
}

template <class T>
TensorRef<T> Tape<T>::grad(int id) const {
  const Node& n = nodes_[std::size_t(id)];
  if (n.grad == nullptr || n.grad_fresh) return {};
  return TensorRef<T>(n.grad, n.value.shape());
}

template <class T>
GradSlot<T> Tape<T>::grad_slot(int id) {
  Node& n = nodes_[std::size_t(id)];
  if (!n.requires_grad) return {};
  if (n.grad == nullptr) {
    n.grad = static_cast<T*>(arena_.allocate(sizeof(T) * std::size_t(n.value.numel())));
    n.grad_fresh = true;
  }
  GradSlot<T> s{TensorRef<T>(n.grad, n.value.shape()), n.grad_fresh};
  n.grad_fresh = false;  // the caller writes every element now
  return s;
}

template <class T>
TensorRef<T> Tape<T>::grad_acc(int id) {
  GradSlot<T> s = grad_slot(id);
  if (s.fresh) std::memset(static_cast<void*>(s.ref.data()), 0, sizeof(T) * std::size_t(s.ref.numel()));
  return s.ref;
}

template <class T>
void Tape<T>::backward(const Var<T>& loss) {
  check(loss, "Tape::backward");
  if (backward_done_) throw std::logic_error("Tape::backward: already run on this tape; call reset() first");
  if (loss.shape().numel() != 1)
    throw std::invalid_argument("Tape::backward: loss must have one element, got shape " + loss.shape().str());
  backward_done_ = true;
  if (!nodes_[std::size_t(loss.id())].requires_grad) return;  // nothing depends on a trainable value
  GradSlot<T> g = grad_slot(loss.id());
  g.ref[0] = g.fresh ? T(1) : g.ref[0] + T(1);
  for (int i = loss.id(); i >= 0; --i) {
    Node& n = nodes_[std::size_t(i)];
    if (n.ctx != nullptr && n.grad != nullptr && !n.grad_fresh) n.ctx->backward(*this, i);
  }
}

template <class T>
void Tape<T>::destroy_contexts() {
  for (BackwardCtx<T>* c : contexts_) c->~BackwardCtx<T>();
  contexts_.clear();
}

template <class T>
void Tape<T>::reset() {
  destroy_contexts();
  nodes_.clear();
  arena_.reset();
  backward_done_ = false;
  ++generation_;
}

template <class T>
T Var<T>::item() const {
  if (!tape_) throw std::invalid_argument("Var::item: variable is empty (default-constructed Var)");
  tape_->check(*this, "Var::item");
  TensorRef<T> v = tape_->value(id_);
  if (v.numel() != 1) throw std::invalid_argument("Var::item: needs one element, got shape " + v.shape().str());
  return v[0];
}

template <class T>
TensorRef<T> Var<T>::grad() const {
  if (!tape_) throw std::invalid_argument("Var::grad: variable is empty (default-constructed Var)");
  tape_->check(*this, "Var::grad");
  TensorRef<T> g = tape_->grad(id_);
  if (!g.empty()) return g;
  return tape_->alloc_zero(tape_->shape(id_));
}

template class Tape<float>;
template class Tape<double>;
template class Var<float>;
template class Var<double>;

}  // namespace mvhr::ad
