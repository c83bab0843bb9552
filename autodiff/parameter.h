// Parameter: a named trainable tensor with its gradient buffer.
#pragma once

#include <string>

#include "autodiff/tensor.h"

namespace mvhr::ad {

template <class T>
struct Parameter {
  std::string name;
  Tensor<T> value;
  Tensor<T> grad;  // same shape as value; accumulated by Tape::backward, cleared by zero_grad()
  bool requires_grad = true;

  Parameter() = default;
  Parameter(std::string n, Tensor<T> v) : name(std::move(n)), value(std::move(v)), grad(value.shape()) {}
  void zero_grad() { grad.fill(T(0)); }
};

}  // namespace mvhr::ad
