// Tensor: a dense row-major float32/float64 array of rank 1-4, owning (Tensor) or borrowed (TensorRef).
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <initializer_list>
#include <span>
#include <string>
#include <type_traits>
#include <vector>

#include "util/assert.h"

namespace mvhr::ad {

using Index = std::int64_t;

enum class DType : std::uint8_t { kFloat32 = 0, kFloat64 = 1 };
std::string to_string(DType d);
DType dtype_from_string(const std::string& s);  // "float32" | "float64"; throws std::invalid_argument otherwise
std::size_t dtype_size(DType d);

template <class T>
constexpr DType dtype_of() {
  static_assert(std::is_same_v<T, float> || std::is_same_v<T, double>, "mvhr tensors are float or double");
  return std::is_same_v<T, float> ? DType::kFloat32 : DType::kFloat64;
}

// The dimensions of a tensor, rank 1..4. A scalar is [1].
class Shape {
 public:
  static constexpr int kMaxRank = 4;
  Shape() = default;  // rank 0: "no shape" (an empty TensorRef)
  Shape(std::initializer_list<Index> dims);
  explicit Shape(std::span<const Index> dims);

  int rank() const { return rank_; }
  Index operator[](int i) const {
    MVHR_ASSERT(i >= 0 && i < rank_);
    return dims_[i];
  }
  Index numel() const;
  // The 2-D view every op computes on: rank 1 [C] is [1, C]; rank >= 2 is [d0, d1*...*dk].
  Index rows() const { return rank_ == 1 ? 1 : dims_[0]; }
  Index cols() const {
    Index c = rank_ == 0 ? 0 : 1;
    for (int i = rank_ == 1 ? 0 : 1; i < rank_; ++i) c *= dims_[std::size_t(i)];
    return c;
  }
  std::span<const Index> dims() const { return {dims_.data(), std::size_t(rank_)}; }
  bool operator==(const Shape& o) const;
  bool operator!=(const Shape& o) const { return !(*this == o); }
  std::string str() const;  // "[N, C]" with numbers, e.g. "[128, 3]"

 private:
  std::array<Index, kMaxRank> dims_{};
  int rank_ = 0;
};

template <class T>
using RowMat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <class T>
using MatMap = Eigen::Map<RowMat<T>>;
template <class T>
using ConstMatMap = Eigen::Map<const RowMat<T>>;
template <class T>
using VecMap = Eigen::Map<Eigen::Matrix<T, Eigen::Dynamic, 1>>;

// A borrowed view: pointer + shape. Cheap to copy; never owns.
template <class T>
class TensorRef {
 public:
  TensorRef() = default;
  TensorRef(T* data, const Shape& shape) : data_(data), shape_(shape) {}

  T* data() const { return data_; }
  const Shape& shape() const { return shape_; }
  Index numel() const { return shape_.numel(); }
  bool empty() const { return data_ == nullptr; }
  Index rows() const { return shape_.rows(); }
  Index cols() const { return shape_.cols(); }
  MatMap<T> mat() const { return MatMap<T>(data_, rows(), cols()); }
  VecMap<T> vec() const { return VecMap<T>(data_, numel()); }
  std::span<T> span() const { return {data_, std::size_t(numel())}; }
  T& operator[](Index i) const { return data_[i]; }

 private:
  T* data_ = nullptr;
  Shape shape_;
};

// An owning tensor with 64-byte aligned storage. Copies are deep.
template <class T>
class Tensor {
 public:
  Tensor() = default;
  explicit Tensor(const Shape& shape) : shape_(shape), data_(std::size_t(shape.numel()), T(0)) {}
  Tensor(const Shape& shape, std::initializer_list<T> values);
  Tensor(const Shape& shape, std::span<const T> values);
  static Tensor zeros(const Shape& shape) { return Tensor(shape); }
  static Tensor full(const Shape& shape, T value);

  const Shape& shape() const { return shape_; }
  Index numel() const { return Index(data_.size()); }
  bool empty() const { return data_.empty(); }
  T* data() { return data_.data(); }
  const T* data() const { return data_.data(); }
  Index rows() const { return shape_.rows(); }
  Index cols() const { return shape_.cols(); }
  MatMap<T> mat() { return MatMap<T>(data(), rows(), cols()); }
  ConstMatMap<T> mat() const { return ConstMatMap<T>(data(), rows(), cols()); }
  VecMap<T> vec() { return VecMap<T>(data(), numel()); }
  Eigen::Map<const Eigen::Matrix<T, Eigen::Dynamic, 1>> vec() const { return {data(), numel()}; }
  std::span<T> span() { return {data(), data_.size()}; }
  std::span<const T> span() const { return {data(), data_.size()}; }
  T& operator[](Index i) { return data_[std::size_t(i)]; }
  const T& operator[](Index i) const { return data_[std::size_t(i)]; }
  // Borrowed views. The const overload hands out a mutable pointer for the tape's constants, which never write.
  TensorRef<T> ref() { return TensorRef<T>(data(), shape_); }
  TensorRef<T> ref() const { return TensorRef<T>(const_cast<T*>(data()), shape_); }
  void fill(T v) { std::fill(data_.begin(), data_.end(), v); }
  // Same element count, new shape; throws std::invalid_argument otherwise.
  void reshape(const Shape& s);
  void resize(const Shape& s) {
    shape_ = s;
    data_.resize(std::size_t(s.numel()));
  }
  template <class U>
  Tensor<U> cast() const {
    Tensor<U> out(shape_);
    for (Index i = 0; i < numel(); ++i) out[i] = U(data_[std::size_t(i)]);
    return out;
  }

 private:
  Shape shape_;
  std::vector<T, Eigen::aligned_allocator<T>> data_;
};

// Copies a borrowed view into a new owning tensor.
template <class T>
Tensor<T> to_tensor(const TensorRef<T>& r) {
  return Tensor<T>(r.shape(), std::span<const T>(r.data(), std::size_t(r.numel())));
}

using Tensorf = Tensor<float>;
using Tensord = Tensor<double>;

}  // namespace mvhr::ad
