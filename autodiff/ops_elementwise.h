// Elementwise ops: broadcasting binary arithmetic, scalar arithmetic and unary activations, each with its VJP.
//
// Broadcasting works on the 2-D view of each operand ([C] is [1, C]; [N, A, B] is [N, A*B]): every dimension of
// the two views must match or be 1, e.g. [N, C] with [1, C], [N, 1] or [1]. The output takes the shape of the
// operand that has the full size (or [R, C] when [R, 1] meets [1, C]).
#pragma once

#include "autodiff/tape.h"

namespace mvhr::ad {

// ---- binary, broadcasting -----------------------------------------------------------------------------------
// d(a+b)/da = 1, d/db = 1
template <class T>
Var<T> add(const Var<T>& a, const Var<T>& b);
// d(a-b)/da = 1, d/db = -1
template <class T>
Var<T> sub(const Var<T>& a, const Var<T>& b);
// d(ab)/da = b, d/db = a
template <class T>
Var<T> mul(const Var<T>& a, const Var<T>& b);
// d(a/b)/da = 1/b, d/db = -a/b²
template <class T>
Var<T> div(const Var<T>& a, const Var<T>& b);

// ---- scalar -------------------------------------------------------------------------------------------------
template <class T>
Var<T> add_scalar(const Var<T>& x, T s);  // x + s; d/dx = 1
template <class T>
Var<T> mul_scalar(const Var<T>& x, T s);  // s·x;   d/dx = s
template <class T>
Var<T> neg(const Var<T>& x);  // −x;    d/dx = −1

// ---- unary --------------------------------------------------------------------------------------------------
template <class T>
Var<T> relu(const Var<T>& x);  // max(x, 0); d = 1[x > 0] (0 at the kink)
template <class T>
Var<T> leaky_relu(const Var<T>& x, T slope = T(0.01));  // d = 1 for x > 0, slope otherwise
template <class T>
Var<T> sigmoid(const Var<T>& x);  // y = 1/(1+e^−x); d = y(1−y)
template <class T>
Var<T> tanh(const Var<T>& x);  // d = 1 − y²
// log(1 + e^(βx))/β, linear above x·β > threshold (as torch); d = sigmoid(βx)
template <class T>
Var<T> softplus(const Var<T>& x, T beta = T(1), T threshold = T(20));
template <class T>
Var<T> exp(const Var<T>& x);  // d = y
template <class T>
Var<T> log(const Var<T>& x);  // d = 1/x
template <class T>
Var<T> sqrt(const Var<T>& x);  // d = 1/(2y)
template <class T>
Var<T> pow(const Var<T>& x, T p);  // x^p; d = p·x^(p−1)
template <class T>
Var<T> square(const Var<T>& x);  // x²; d = 2x
template <class T>
Var<T> abs(const Var<T>& x);  // d = sign(x) (0 at 0)
template <class T>
Var<T> clamp(const Var<T>& x, T lo, T hi);  // d = 1[lo ≤ x ≤ hi]
// Stops the gradient: same value, no backward.
template <class T>
Var<T> detach(const Var<T>& x);

// ---- operators ----------------------------------------------------------------------------------------------
template <class T>
Var<T> operator+(const Var<T>& a, const Var<T>& b) {
  return add(a, b);
}
template <class T>
Var<T> operator-(const Var<T>& a, const Var<T>& b) {
  return sub(a, b);
}
template <class T>
Var<T> operator*(const Var<T>& a, const Var<T>& b) {
  return mul(a, b);
}
template <class T>
Var<T> operator/(const Var<T>& a, const Var<T>& b) {
  return div(a, b);
}
template <class T>
Var<T> operator-(const Var<T>& a) {
  return neg(a);
}
template <class T>
Var<T> operator+(const Var<T>& a, T s) {
  return add_scalar(a, s);
}
template <class T>
Var<T> operator+(T s, const Var<T>& a) {
  return add_scalar(a, s);
}
template <class T>
Var<T> operator-(const Var<T>& a, T s) {
  return add_scalar(a, -s);
}
template <class T>
Var<T> operator-(T s, const Var<T>& a) {
  return add_scalar(neg(a), s);
}
template <class T>
Var<T> operator*(const Var<T>& a, T s) {
  return mul_scalar(a, s);
}
template <class T>
Var<T> operator*(T s, const Var<T>& a) {
  return mul_scalar(a, s);
}
template <class T>
Var<T> operator/(const Var<T>& a, T s) {
  return mul_scalar(a, T(1) / s);
}

// Shape of the broadcast of a and b, or std::invalid_argument naming `op` and both shapes.
Shape broadcast_shape(const Shape& a, const Shape& b, const char* op);

}  // namespace mvhr::ad
