#include "fusion/cross_modal.h"

#include <stdexcept>

#include "autodiff/op_helpers.h"
#include "autodiff/ops.h"

namespace mvhr::fusion {

template <class T>
CrossModalFusion<T>::CrossModalFusion(ad::ParameterStore<T>& store, const std::string& name, ad::Index F, ad::Index G,
                                      const CrossModalOptions& o, std::uint64_t seed)
    : options_(o), F_(F), G_(G) {
  ad::MlpSpec spec;
  spec.dims.push_back(F + G);
  for (int h : o.hidden) spec.dims.push_back(h);
  spec.dims.push_back(F);
  mlp_ = ad::Mlp<T>(store, name, spec, seed);
  // The residual starts at zero (last layer zero), so f̃ = f at initialisation and the stage-1 decoding is intact
  // when stage 2 starts from its checkpoint.
  const std::string last = name + ".layers." + std::to_string(spec.dims.size() - 2);
  store.get(last + ".weight").value.fill(T(0));
  if (auto* b = store.find(last + ".bias")) b->value.fill(T(0));
}

template <class T>
ad::Var<T> CrossModalFusion<T>::forward(ad::Tape<T>& tape, const ad::Var<T>& f, const ad::Var<T>& g,
                                        std::span<const std::int32_t> token) const {
  if (f.shape().rank() != 2 || f.shape()[1] != F_)
    ad::shape_error("CrossModalFusion", "features", "[T, " + std::to_string(F_) + "]", f.shape());
  const ad::Index T_ = f.shape()[0], S = ad::Index(token.size());
  if (S == 0) return f;
  if (g.shape() != ad::Shape{S, G_})
    ad::shape_error("CrossModalFusion", "samples", "[" + std::to_string(S) + ", " + std::to_string(G_) + "]",
                    g.shape());
  // View weights w = m / (Σ m + δ) per sample (m = 1 for every visible sample listed).
  std::vector<double> count(std::size_t(T_), 0);
  for (std::int32_t t : token) {
    if (t < 0 || t >= T_) throw std::invalid_argument("CrossModalFusion: sample token index out of range");
    count[std::size_t(t)] += 1;
  }
  ad::Tensor<T> w(ad::Shape{S, 1});
  for (ad::Index s = 0; s < S; ++s) w[s] = T(1.0 / (count[std::size_t(token[std::size_t(s)])] + options_.delta));
  const ad::Var<T> x = ad::concat({ad::gather_rows(f, token), g}, 1);
  const ad::Var<T> delta = ad::segment_sum(mlp_.forward(tape, x) * tape.constant_copy(w.ref()), token, T_);
  return f + delta;
}

template class CrossModalFusion<float>;
template class CrossModalFusion<double>;

}  // namespace mvhr::fusion
