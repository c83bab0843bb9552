#include "autodiff/tensor.h"

#include <algorithm>
#include <stdexcept>

namespace mvhr::ad {

std::string to_string(DType d) { return d == DType::kFloat32 ? "float32" : "float64"; }

DType dtype_from_string(const std::string& s) {
  if (s == "float32") return DType::kFloat32;
  if (s == "float64") return DType::kFloat64;
  throw std::invalid_argument("dtype must be float32 or float64, got '" + s + "'");
}

std::size_t dtype_size(DType d) { return d == DType::kFloat32 ? 4 : 8; }

Shape::Shape(std::initializer_list<Index> dims) : Shape(std::span<const Index>(dims.begin(), dims.size())) {}

Shape::Shape(std::span<const Index> dims) {
  if (dims.empty() || dims.size() > std::size_t(kMaxRank))
    throw std::invalid_argument("tensor rank must be 1..4, got " + std::to_string(dims.size()));
  rank_ = int(dims.size());
  Index n = 1;
  for (int i = 0; i < rank_; ++i) {
    if (dims[std::size_t(i)] < 0)
      throw std::invalid_argument("tensor dimensions must be >= 0, got " + std::to_string(dims[std::size_t(i)]) +
                                  " at axis " + std::to_string(i));
    if (__builtin_mul_overflow(n, dims[std::size_t(i)], &n) || n > (Index(1) << 48))
      throw std::invalid_argument("tensor shape is too large (more than 2^48 elements)");
    dims_[std::size_t(i)] = dims[std::size_t(i)];
  }
}

Index Shape::numel() const {
  if (rank_ == 0) return 0;
  Index n = 1;
  for (int i = 0; i < rank_; ++i) n *= dims_[std::size_t(i)];
  return n;
}

bool Shape::operator==(const Shape& o) const {
  if (rank_ != o.rank_) return false;
  for (int i = 0; i < rank_; ++i)
    if (dims_[std::size_t(i)] != o.dims_[std::size_t(i)]) return false;
  return true;
}

std::string Shape::str() const {
  std::string s = "[";
  for (int i = 0; i < rank_; ++i) {
    if (i) s += ", ";
    s += std::to_string(dims_[std::size_t(i)]);
  }
  return s + "]";
}

template <class T>
Tensor<T>::Tensor(const Shape& shape, std::initializer_list<T> values)
    : Tensor(shape, std::span<const T>(values.begin(), values.size())) {}

template <class T>
Tensor<T>::Tensor(const Shape& shape, std::span<const T> values) : shape_(shape) {
  if (Index(values.size()) != shape.numel())
    throw std::invalid_argument("tensor of shape " + shape.str() + " needs " + std::to_string(shape.numel()) +
                                " values, got " + std::to_string(values.size()));
  data_.assign(values.begin(), values.end());
}

template <class T>
Tensor<T> Tensor<T>::full(const Shape& shape, T value) {
  Tensor t(shape);
  t.fill(value);
  return t;
}

template <class T>
void Tensor<T>::reshape(const Shape& s) {
  if (s.numel() != numel())
    throw std::invalid_argument("cannot reshape " + shape_.str() + " to " + s.str() + ": element counts differ");
  shape_ = s;
}

template class Tensor<float>;
template class Tensor<double>;

}  // namespace mvhr::ad
