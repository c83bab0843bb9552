// nn: the named parameter registry, Linear layers with seeded initialisation, and MLPs built from a spec.
#pragma once

#include <cstdint>
#include <deque>
#include <map>
#include <string>
#include <vector>

#include "autodiff/ops_linalg.h"
#include "autodiff/parameter.h"
#include "autodiff/tape.h"

namespace mvhr::ad {

// Owns named parameters in creation order; addresses are stable for the store's lifetime.
template <class T>
class ParameterStore {
 public:
  // Creates a zero parameter; throws std::invalid_argument when the name exists.
  Parameter<T>& create(const std::string& name, const Shape& shape);
  Parameter<T>* find(const std::string& name);
  const Parameter<T>* find(const std::string& name) const;
  // Throws std::invalid_argument naming the parameter when it does not exist.
  Parameter<T>& get(const std::string& name);
  std::vector<Parameter<T>*> all();
  std::vector<const Parameter<T>*> all() const;
  // Parameters whose name starts with `prefix` (e.g. "gaussian_head.").
  std::vector<Parameter<T>*> with_prefix(const std::string& prefix);
  void set_requires_grad(const std::string& prefix, bool on);
  void zero_grad();
  std::size_t size() const { return params_.size(); }
  Index num_scalars() const;

 private:
  std::deque<Parameter<T>> params_;
  std::map<std::string, std::size_t> index_;
};

enum class Init : std::uint8_t { kKaimingUniform, kKaimingNormal, kXavierUniform, kXavierNormal, kZeros };
std::string to_string(Init i);
Init init_from_string(const std::string& s);  // kaiming_uniform|kaiming_normal|xavier_uniform|xavier_normal|zeros

// Fills w [out, in]: Kaiming (He, gain √2 for ReLU): U(±√(6/in)) or N(0, 2/in); Xavier (Glorot):
// U(±√(6/(in+out))) or N(0, 2/(in+out)). The stream is seeded by (seed, name), so adding a layer elsewhere
// never changes this layer's initial values.
template <class T>
void init_weight(Tensor<T>& w, Init init, std::uint64_t seed, const std::string& name);

// y = act(x·Wᵀ + b). Parameters "<name>.weight" [out, in] and "<name>.bias" [out] (zeros).
template <class T>
class Linear {
 public:
  Linear() = default;
  Linear(ParameterStore<T>& store, const std::string& name, Index in, Index out, bool bias = true,
         Init init = Init::kKaimingUniform, std::uint64_t seed = 0);
  Var<T> forward(Tape<T>& tape, const Var<T>& x, Activation act = Activation::kNone, T slope = T(0.01)) const;
  Index in() const { return in_; }
  Index out() const { return out_; }

 private:
  Parameter<T>* weight_ = nullptr;
  Parameter<T>* bias_ = nullptr;
  Index in_ = 0, out_ = 0;
};

struct MlpSpec {
  std::vector<Index> dims;  // [in, hidden..., out], at least 2 entries
  Activation hidden = Activation::kRelu;
  Activation output = Activation::kNone;
  bool bias = true;
  Init init = Init::kKaimingUniform;
  double leaky_slope = 0.01;
  std::string validate() const;  // "" when valid, else a message naming the field
};

// Linear layers "<name>.layers.<k>" with the hidden activation between them and the output activation last.
template <class T>
class Mlp {
 public:
  Mlp() = default;
  Mlp(ParameterStore<T>& store, const std::string& name, const MlpSpec& spec, std::uint64_t seed = 0);
  Var<T> forward(Tape<T>& tape, const Var<T>& x) const;
  const MlpSpec& spec() const { return spec_; }

 private:
  MlpSpec spec_;
  std::vector<Linear<T>> layers_;
};

}  // namespace mvhr::ad
