#include "autodiff/optim.h"

#include <type_traits>

#include <cmath>
#include <stdexcept>

#include "autodiff/parallel.h"

namespace mvhr::ad {

template <class T>
Optimizer<T>::Optimizer(std::vector<Parameter<T>*> params) : params_(std::move(params)) {
  for (std::size_t i = 0; i < params_.size(); ++i)
    if (params_[i] == nullptr) throw std::invalid_argument("optimizer: parameter " + std::to_string(i) + " is null");
}

template <class T>
void check_param(const Parameter<T>& p, const char* opt) {
  if (p.grad.shape() != p.value.shape())
    throw std::invalid_argument(std::string(opt) + ": parameter '" + p.name + "' has gradient shape " +
                                p.grad.shape().str() + ", value shape " + p.value.shape().str());
}

template <class T>
void Optimizer<T>::zero_grad() {
  for (Parameter<T>* p : params_) p->zero_grad();
}

template <class T>
std::vector<std::pair<std::string, Tensor<T>*>> Optimizer<T>::state_tensors() {
  std::vector<std::pair<std::string, Tensor<T>*>> out;
  for (std::size_t k = 0; k < state_names_.size(); ++k)
    for (std::size_t i = 0; i < params_.size(); ++i)
      out.emplace_back(params_[i]->name + "/" + state_names_[k], &state_[k][i]);
  return out;
}

std::string AdamOptions::validate() const {
  if (!(beta1 >= 0 && beta1 < 1)) return "adam.beta1 = " + std::to_string(beta1) + ": must be in [0, 1)";
  if (!(beta2 >= 0 && beta2 < 1)) return "adam.beta2 = " + std::to_string(beta2) + ": must be in [0, 1)";
  if (!(eps > 0)) return "adam.eps = " + std::to_string(eps) + ": must be > 0";
  if (!(weight_decay >= 0)) return "adam.weight_decay = " + std::to_string(weight_decay) + ": must be >= 0";
  return "";
}

template <class T>
Adam<T>::Adam(std::vector<Parameter<T>*> params, const AdamOptions& options)
    : Optimizer<T>(std::move(params)), options_(options) {
  if (std::string e = options.validate(); !e.empty()) throw std::invalid_argument(e);
  this->state_names_ = {"exp_avg", "exp_avg_sq"};
  this->state_.resize(2);
  for (Parameter<T>* p : this->params_)
    for (auto& s : this->state_) s.emplace_back(p->value.shape());
}

template <class T>
void Adam<T>::step(double lr) {
  const std::int64_t t = ++this->steps_;
  const T b1 = T(options_.beta1), b2 = T(options_.beta2), eps = T(options_.eps);
  const T c1 = T(1.0 - std::pow(options_.beta1, double(t))), c2 = T(1.0 - std::pow(options_.beta2, double(t)));
  const T lr_t = T(lr), wd = T(options_.weight_decay);
  const bool decoupled = options_.decoupled;
  for (std::size_t k = 0; k < this->params_.size(); ++k) {
    Parameter<T>& p = *this->params_[k];
    if (!p.requires_grad) continue;
    check_param(p, "adam");
    T* pw = p.value.data();
    const T* pg = p.grad.data();
    T* pm = this->state_[0][k].data();
    T* pv = this->state_[1][k].data();
    // One branch-free loop per weight-decay mode, so that it vectorises (with sqrt and division exact in every
    // lane, the updates are the same to the bit as element by element; optim.cc is built with -fno-math-errno).
    auto update = [=](auto mode) {
      parallel_for(p.value.numel(), 12, [=](Index s, Index e) {
        T* __restrict w = pw;
        const T* __restrict g = pg;
        T* __restrict m = pm;
        T* __restrict v = pv;
        for (Index i = s; i < e; ++i) {
          T gi = g[i];
          if constexpr (decltype(mode)::value == 1) w[i] -= lr_t * wd * w[i];  // decoupled
          if constexpr (decltype(mode)::value == 2) gi += wd * w[i];           // L2 in the gradient
          m[i] = b1 * m[i] + (T(1) - b1) * gi;
          v[i] = b2 * v[i] + (T(1) - b2) * gi * gi;
          w[i] -= lr_t * (m[i] / c1) / (std::sqrt(v[i] / c2) + eps);
        }
      });
    };
    if (wd == T(0))
      update(std::integral_constant<int, 0>{});
    else if (decoupled)
      update(std::integral_constant<int, 1>{});
    else
      update(std::integral_constant<int, 2>{});
  }
}

std::string SgdOptions::validate() const {
  if (!(momentum >= 0)) return "sgd.momentum = " + std::to_string(momentum) + ": must be >= 0";
  if (!(weight_decay >= 0)) return "sgd.weight_decay = " + std::to_string(weight_decay) + ": must be >= 0";
  if (nesterov && (momentum <= 0 || dampening != 0)) return "sgd.nesterov = true: needs momentum > 0 and dampening = 0";
  return "";
}

template <class T>
Sgd<T>::Sgd(std::vector<Parameter<T>*> params, const SgdOptions& options)
    : Optimizer<T>(std::move(params)), options_(options) {
  if (std::string e = options.validate(); !e.empty()) throw std::invalid_argument(e);
  if (options_.momentum > 0) {
    this->state_names_ = {"momentum_buffer"};
    this->state_.resize(1);
    for (Parameter<T>* p : this->params_) this->state_[0].emplace_back(p->value.shape());
  }
}

template <class T>
void Sgd<T>::step(double lr) {
  const bool first = this->steps_ == 0;
  ++this->steps_;
  const T mu = T(options_.momentum), damp = T(options_.dampening), wd = T(options_.weight_decay), lr_t = T(lr);
  const bool nesterov = options_.nesterov, use_mom = options_.momentum > 0;
  for (std::size_t k = 0; k < this->params_.size(); ++k) {
    Parameter<T>& p = *this->params_[k];
    if (!p.requires_grad) continue;
    check_param(p, "sgd");
    T* w = p.value.data();
    const T* g = p.grad.data();
    T* b = use_mom ? this->state_[0][k].data() : nullptr;
    parallel_for(p.value.numel(), 6, [&](Index s, Index e) {
      for (Index i = s; i < e; ++i) {
        T gi = g[i] + wd * w[i];
        if (use_mom) {
          b[i] = first ? gi : mu * b[i] + (T(1) - damp) * gi;
          gi = nesterov ? gi + mu * b[i] : b[i];
        }
        w[i] -= lr_t * gi;
      }
    });
  }
}

template <class T>
double clip_grad_norm(const std::vector<Parameter<T>*>& params, double max_norm) {
  if (!(max_norm > 0))
    throw std::invalid_argument("clip_grad_norm: max_norm must be > 0, got " + std::to_string(max_norm));
  double sq = 0;
  for (const Parameter<T>* p : params) {
    if (!p->requires_grad) continue;
    const T* g = p->grad.data();
    sq += parallel_sum<double>(p->grad.numel(), [&](Index s, Index e) {
      double a = 0;
      for (Index i = s; i < e; ++i) a += double(g[i]) * double(g[i]);
      return a;
    });
  }
  const double norm = std::sqrt(sq);
  if (!std::isfinite(norm) || norm <= max_norm) return norm;
  const T scale = T(max_norm / (norm + 1e-6));
  for (Parameter<T>* p : params) {
    if (!p->requires_grad) continue;
    T* g = p->grad.data();
    parallel_for(p->grad.numel(), 1, [&](Index s, Index e) {
      for (Index i = s; i < e; ++i) g[i] *= scale;
    });
  }
  return norm;
}

std::string to_string(ScheduleKind k) {
  switch (k) {
    case ScheduleKind::kConstant:
      return "constant";
    case ScheduleKind::kStep:
      return "step";
    case ScheduleKind::kCosine:
      return "cosine";
  }
  return "?";
}

ScheduleKind schedule_from_string(const std::string& s) {
  for (ScheduleKind k : {ScheduleKind::kConstant, ScheduleKind::kStep, ScheduleKind::kCosine})
    if (to_string(k) == s) return k;
  throw std::invalid_argument("schedule must be one of constant, step, cosine; got '" + s + "'");
}

double LrSchedule::at(std::int64_t step) const {
  if (warmup_steps > 0 && step < warmup_steps) return base_lr * double(step + 1) / double(warmup_steps);
  const std::int64_t s = step - warmup_steps;
  switch (kind) {
    case ScheduleKind::kConstant:
      return base_lr;
    case ScheduleKind::kStep:
      return base_lr * std::pow(gamma, double(s / step_size));
    case ScheduleKind::kCosine: {
      const double span = double(std::max<std::int64_t>(total_steps - warmup_steps, 1));
      const double p = std::clamp(double(s) / span, 0.0, 1.0);
      return min_lr + 0.5 * (base_lr - min_lr) * (1 + std::cos(M_PI * p));
    }
  }
  return base_lr;
}

std::string LrSchedule::validate() const {
  if (!(base_lr > 0)) return "lr = " + std::to_string(base_lr) + ": must be > 0";
  if (warmup_steps < 0) return "warmup_steps = " + std::to_string(warmup_steps) + ": must be >= 0";
  if (kind == ScheduleKind::kStep && step_size <= 0)
    return "step_size = " + std::to_string(step_size) + ": must be > 0 for the step schedule";
  if (kind == ScheduleKind::kStep && !(gamma > 0 && gamma <= 1))
    return "gamma = " + std::to_string(gamma) + ": must be in (0, 1]";
  if (kind == ScheduleKind::kCosine && total_steps <= warmup_steps)
    return "total_steps = " + std::to_string(total_steps) + ": must be > warmup_steps (" +
           std::to_string(warmup_steps) + ") for the cosine schedule";
  if (kind == ScheduleKind::kCosine && !(min_lr >= 0 && min_lr <= base_lr))
    return "min_lr = " + std::to_string(min_lr) + ": must be in [0, lr]";
  return "";
}

template class Optimizer<float>;
template class Optimizer<double>;
template class Adam<float>;
template class Adam<double>;
template class Sgd<float>;
template class Sgd<double>;
template double clip_grad_norm(const std::vector<Parameter<float>*>&, double);
template double clip_grad_norm(const std::vector<Parameter<double>*>&, double);

}  // namespace mvhr::ad
