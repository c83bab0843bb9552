#include "autodiff/nn.h"

#include <cmath>
#include <random>
#include <stdexcept>

namespace mvhr::ad {

template <class T>
Parameter<T>& ParameterStore<T>::create(const std::string& name, const Shape& shape) {
  if (name.empty()) throw std::invalid_argument("ParameterStore: parameter name is empty");
  if (index_.count(name)) throw std::invalid_argument("ParameterStore: parameter '" + name + "' already exists");
  params_.emplace_back(name, Tensor<T>(shape));  // may throw: the index is only updated after
  index_[name] = params_.size() - 1;
  return params_.back();
}

template <class T>
Parameter<T>* ParameterStore<T>::find(const std::string& name) {
  auto it = index_.find(name);
  return it == index_.end() ? nullptr : &params_[it->second];
}

template <class T>
const Parameter<T>* ParameterStore<T>::find(const std::string& name) const {
  auto it = index_.find(name);
  return it == index_.end() ? nullptr : &params_[it->second];
}

template <class T>
Parameter<T>& ParameterStore<T>::get(const std::string& name) {
  Parameter<T>* p = find(name);
  if (!p) throw std::invalid_argument("ParameterStore: no parameter named '" + name + "'");
  return *p;
}

template <class T>
std::vector<Parameter<T>*> ParameterStore<T>::all() {
  std::vector<Parameter<T>*> v;
  for (auto& p : params_) v.push_back(&p);
  return v;
}

template <class T>
std::vector<const Parameter<T>*> ParameterStore<T>::all() const {
  std::vector<const Parameter<T>*> v;
  for (auto& p : params_) v.push_back(&p);
  return v;
}

template <class T>
std::vector<Parameter<T>*> ParameterStore<T>::with_prefix(const std::string& prefix) {
  std::vector<Parameter<T>*> v;
  for (auto& p : params_)
    if (p.name.compare(0, prefix.size(), prefix) == 0) v.push_back(&p);
  return v;
}

template <class T>
void ParameterStore<T>::set_requires_grad(const std::string& prefix, bool on) {
  for (Parameter<T>* p : with_prefix(prefix)) p->requires_grad = on;
}

template <class T>
void ParameterStore<T>::zero_grad() {
  for (auto& p : params_) p.zero_grad();
}

template <class T>
Index ParameterStore<T>::num_scalars() const {
  Index n = 0;
  for (auto& p : params_) n += p.value.numel();
  return n;
}

std::string to_string(Init i) {
  switch (i) {
    case Init::kKaimingUniform:
      return "kaiming_uniform";
    case Init::kKaimingNormal:
      return "kaiming_normal";
    case Init::kXavierUniform:
      return "xavier_uniform";
    case Init::kXavierNormal:
      return "xavier_normal";
    case Init::kZeros:
      return "zeros";
  }
  return "?";
}

Init init_from_string(const std::string& s) {
  for (Init i : {Init::kKaimingUniform, Init::kKaimingNormal, Init::kXavierUniform, Init::kXavierNormal, Init::kZeros})
    if (to_string(i) == s) return i;
  throw std::invalid_argument(
      "init must be one of kaiming_uniform, kaiming_normal, xavier_uniform, xavier_normal, zeros; got '" + s + "'");
}

namespace {
std::uint64_t fnv1a(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h;
}
}  // namespace

template <class T>
void init_weight(Tensor<T>& w, Init init, std::uint64_t seed, const std::string& name) {
  if (w.shape().rank() != 2)
    throw std::invalid_argument("init_weight: " + name + " must be [out, in], got " + w.shape().str());
  const double out = double(w.shape()[0]), in = double(w.shape()[1]);
  std::mt19937_64 rng(seed ^ fnv1a(name));
  switch (init) {
    case Init::kZeros:
      w.fill(T(0));
      return;
    case Init::kKaimingUniform:
    case Init::kXavierUniform: {
      const double bound = init == Init::kKaimingUniform ? std::sqrt(6.0 / in) : std::sqrt(6.0 / (in + out));
      std::uniform_real_distribution<double> u(-bound, bound);
      for (Index i = 0; i < w.numel(); ++i) w[i] = T(u(rng));
      return;
    }
    case Init::kKaimingNormal:
    case Init::kXavierNormal: {
      const double sd = init == Init::kKaimingNormal ? std::sqrt(2.0 / in) : std::sqrt(2.0 / (in + out));
      std::normal_distribution<double> n(0.0, sd);
      for (Index i = 0; i < w.numel(); ++i) w[i] = T(n(rng));
      return;
    }
  }
}

template <class T>
Linear<T>::Linear(ParameterStore<T>& store, const std::string& name, Index in, Index out, bool bias, Init init,
                  std::uint64_t seed)
    : in_(in), out_(out) {
  if (in <= 0 || out <= 0)
    throw std::invalid_argument("Linear " + name + ": sizes must be > 0, got in=" + std::to_string(in) +
                                " out=" + std::to_string(out));
  weight_ = &store.create(name + ".weight", Shape{out, in});
  init_weight(weight_->value, init, seed, weight_->name);
  if (bias) bias_ = &store.create(name + ".bias", Shape{out});
}

template <class T>
Var<T> Linear<T>::forward(Tape<T>& tape, const Var<T>& x, Activation act, T slope) const {
  MVHR_ASSERT(weight_ != nullptr, "Linear used before construction");
  return linear(x, tape.param(*weight_), bias_ ? tape.param(*bias_) : Var<T>{}, act, slope);
}

std::string MlpSpec::validate() const {
  if (dims.size() < 2) return "mlp dims must list at least [in, out], got " + std::to_string(dims.size()) + " entries";
  for (std::size_t i = 0; i < dims.size(); ++i)
    if (dims[i] <= 0) return "mlp dims[" + std::to_string(i) + "] = " + std::to_string(dims[i]) + " must be > 0";
  if (!(leaky_slope >= 0)) return "mlp leaky_slope = " + std::to_string(leaky_slope) + " must be >= 0";
  return "";
}

template <class T>
Mlp<T>::Mlp(ParameterStore<T>& store, const std::string& name, const MlpSpec& spec, std::uint64_t seed) : spec_(spec) {
  if (std::string err = spec.validate(); !err.empty()) throw std::invalid_argument("Mlp " + name + ": " + err);
  for (std::size_t k = 0; k + 1 < spec.dims.size(); ++k)
    layers_.emplace_back(store, name + ".layers." + std::to_string(k), spec.dims[k], spec.dims[k + 1], spec.bias,
                         spec.init, seed);
}

template <class T>
Var<T> Mlp<T>::forward(Tape<T>& tape, const Var<T>& x) const {
  Var<T> h = x;
  for (std::size_t k = 0; k < layers_.size(); ++k) {
    const bool last = k + 1 == layers_.size();
    h = layers_[k].forward(tape, h, last ? spec_.output : spec_.hidden, T(spec_.leaky_slope));
  }
  return h;
}

template class ParameterStore<float>;
template class ParameterStore<double>;
template class Linear<float>;
template class Linear<double>;
template class Mlp<float>;
template class Mlp<double>;
template void init_weight(Tensor<float>&, Init, std::uint64_t, const std::string&);
template void init_weight(Tensor<double>&, Init, std::uint64_t, const std::string&);

}  // namespace mvhr::ad
