#include "smpl/regression.h"

#include <cmath>
#include <limits>
#include <stdexcept>

#include "autodiff/op_helpers.h"
#include "autodiff/ops.h"
#include "geom/rotation.h"

namespace mvhr::smpl {

namespace {

std::string check_pooling_options(const PersonPoolingOptions& o) {
  for (std::size_t k = 0; k < o.hidden.size(); ++k)
    if (o.hidden[k] <= 0) return "hidden[" + std::to_string(k) + "] = " + std::to_string(o.hidden[k]) + ": must be > 0";
  if (o.token_dim <= 0) return "token_dim = " + std::to_string(o.token_dim) + ": must be > 0";
  if (!(o.gamma > 0)) return "gamma = " + std::to_string(o.gamma) + ": must be > 0";
  if (!(o.s_min >= 0)) return "s_min = " + std::to_string(o.s_min) + ": must be >= 0";
  if (!(o.eps > 0)) return "eps = " + std::to_string(o.eps) + ": must be > 0";
  return "";
}

std::string check_head_options(const SmplHeadOptions& o) {
  for (std::size_t k = 0; k < o.hidden.size(); ++k)
    if (o.hidden[k] <= 0) return "hidden[" + std::to_string(k) + "] = " + std::to_string(o.hidden[k]) + ": must be > 0";
  if (!(o.scale_eps > 0 && o.scale_eps < 1))
    return "scale_eps = " + std::to_string(o.scale_eps) + ": must be in (0, 1)";
  if (o.num_betas < 1 || o.num_betas > 300) return "num_betas = " + std::to_string(o.num_betas) + ": must be in 1..300";
  return "";
}

}  // namespace

template <class T>
std::vector<std::int32_t> PooledPersons<T>::valid_rows() const {
  std::vector<std::int32_t> rows;
  for (std::size_t p = 0; p < valid.size(); ++p)
    if (valid[p]) rows.push_back(std::int32_t(p));
  return rows;
}

// ---- PersonPooling ----------------------------------------------------------------------------------------------

template <class T>
PersonPooling<T>::PersonPooling(ad::ParameterStore<T>& store, const std::string& name, ad::Index feature_dim,
                                const PersonPoolingOptions& o, std::uint64_t seed)
    : options_(o), F_(feature_dim) {
  if (std::string err = check_pooling_options(o); !err.empty())
    throw std::invalid_argument("PersonPooling " + name + ": Invalid configuration. " + err);
  if (feature_dim <= 0)
    throw std::invalid_argument("PersonPooling " + name + ": feature_dim must be > 0, got " +
                                std::to_string(feature_dim));
  ad::MlpSpec spec;
  spec.dims.push_back(o.moments ? 4 * feature_dim + 3 : feature_dim + 3);
  for (int h : o.hidden) spec.dims.push_back(h);
  spec.dims.push_back(o.token_dim);
  mlp_ = ad::Mlp<T>(store, name, spec, seed);
}

template <class T>
PooledPersons<T> PersonPooling<T>::forward(ad::Tape<T>& tape, const ad::Var<T>& f, const ad::Var<T>& p,
                                           const ad::Var<T>& h, std::span<const std::int32_t> labels, int num_persons,
                                           const ad::Var<T>* references,
                                           std::span<const std::uint8_t> has_reference) const {
  ad::same_tape("PersonPooling", f, p, h);
  if (f.shape().rank() != 2 || f.shape()[1] != F_)
    ad::shape_error("PersonPooling", "features", "[N, " + std::to_string(F_) + "]", f.shape());
  const ad::Index N = f.shape()[0];
  if (p.shape() != ad::Shape{N, 3})
    ad::shape_error("PersonPooling", "positions", "[" + std::to_string(N) + ", 3]", p.shape());
  if (h.shape() != ad::Shape{N} && h.shape() != ad::Shape{N, 1})
    ad::shape_error("PersonPooling", "human", "[" + std::to_string(N) + "] or [" + std::to_string(N) + ", 1]",
                    h.shape());
  if (ad::Index(labels.size()) != N)
    throw std::invalid_argument("PersonPooling: labels has " + std::to_string(labels.size()) +
                                " entries, features has " + std::to_string(N) + " rows");
  if (num_persons < 0)
    throw std::invalid_argument("PersonPooling: num_persons must be >= 0, got " + std::to_string(num_persons));
  if (references) {
    ad::same_tape("PersonPooling", f, *references);
    if (references->shape() != ad::Shape{num_persons, 3})
      ad::shape_error("PersonPooling", "references", "[" + std::to_string(num_persons) + ", 3]", references->shape());
    if (ad::Index(has_reference.size()) != num_persons)
      throw std::invalid_argument("PersonPooling: has_reference has " + std::to_string(has_reference.size()) +
                                  " entries for " + std::to_string(num_persons) + " persons");
  } else if (!has_reference.empty()) {
    throw std::invalid_argument("PersonPooling: has_reference given without references");
  }
  std::vector<std::int32_t> sel, seg;  // person tokens and their rows ℓ − 1
  for (std::size_t i = 0; i < labels.size(); ++i) {
    if (labels[i] < 0 || labels[i] > num_persons)
      throw std::invalid_argument("PersonPooling: labels[" + std::to_string(i) + "] = " + std::to_string(labels[i]) +
                                  " outside 0.." + std::to_string(num_persons));
    if (labels[i] > 0) {
      sel.push_back(std::int32_t(i));
      seg.push_back(labels[i] - 1);
    }
  }
  PooledPersons<T> out;
  const ad::Index P = num_persons, D = options_.token_dim;
  if (P == 0) return out;
  out.validity.assign(std::size_t(P), 0.0);
  out.valid.assign(std::size_t(P), 0);
  if (sel.empty()) {  // nobody has tokens: zeros, no gradient
    out.tokens = tape.constant(tape.alloc_zero(ad::Shape{P, D}));
    out.centroids = tape.constant(tape.alloc_zero(ad::Shape{P, 3}));
    out.weight_sums = tape.constant(tape.alloc_zero(ad::Shape{P, 1}));
    return out;
  }
  const T eps = T(options_.eps);
  const ad::Var<T> h_sel = ad::gather_rows(ad::reshape(h, ad::Shape{N, 1}), sel);  // [M, 1]
  const ad::Var<T> w = options_.gamma == 1.0 ? h_sel : ad::pow(h_sel, T(options_.gamma));
  const ad::Var<T> p_sel = ad::gather_rows(p, sel);  // [M, 3]
  const ad::Var<T> W = ad::segment_sum(w, seg, P);   // [P, 1] s_p
  // c_p = Σ w p / Σ w; the denominator is clamped at ε so that a person without weight gets 0, not NaN.
  ad::Var<T> c = ad::segment_sum(w * p_sel, seg, P) / ad::clamp(W, eps, std::numeric_limits<T>::max());
  if (references) {  // c ← (1 − m) c + m r, m the persons with a reference
    ad::Tensor<T> m(ad::Shape{P, 1}), keep(ad::Shape{P, 1});
    for (ad::Index k = 0; k < P; ++k) m[k] = has_reference[std::size_t(k)] ? T(1) : T(0), keep[k] = T(1) - m[k];
    c = c * tape.constant_copy(keep.ref()) + *references * tape.constant_copy(m.ref());
  }
  const ad::Var<T> rel = p_sel - ad::gather_rows(c, seg);  // [M, 3]
  const ad::Var<T> x = options_.position_scale == 1.0 ? rel : rel * T(options_.position_scale);
  const ad::Var<T> fs = ad::gather_rows(f, sel);
  const ad::Var<T> d = mlp_.forward(
      tape,
      options_.moments
          ? ad::concat({fs, x, fs * ad::slice(x, 1, 0, 1), fs * ad::slice(x, 1, 1, 2), fs * ad::slice(x, 1, 2, 3)}, 1)
          : ad::concat({fs, x}, 1));  // [M, D]
  out.tokens = ad::segment_sum(w * d, seg, P) / (W + eps);
  out.centroids = c;
  out.weight_sums = W;
  std::vector<int> count(std::size_t(P), 0);
  for (std::int32_t k : seg) ++count[std::size_t(k)];
  const ad::TensorRef<T> Wv = W.value();
  for (ad::Index k = 0; k < P; ++k) {
    const double s = double(Wv[k]);
    out.validity[std::size_t(k)] = s;
    out.valid[std::size_t(k)] = count[std::size_t(k)] > 0 && s >= options_.s_min && s >= options_.eps;
  }
  return out;
}

// ---- SmplHead ------------------------------------------------------------------------------------------------

template <class T>
SmplHead<T>::SmplHead(ad::ParameterStore<T>& store, const std::string& name, ad::Index in_dim, const SmplHeadOptions& o,
                      std::uint64_t seed)
    : options_(o), in_dim_(in_dim) {
  if (std::string err = check_head_options(o); !err.empty())
    throw std::invalid_argument("SmplHead " + name + ": Invalid configuration. " + err);
  if (in_dim <= 0)
    throw std::invalid_argument("SmplHead " + name + ": in_dim must be > 0, got " + std::to_string(in_dim));
  ad::Index z_dim = in_dim;
  if (!o.hidden.empty()) {
    ad::MlpSpec spec;
    spec.dims.push_back(in_dim);
    for (int h : o.hidden) spec.dims.push_back(h);
    spec.output = ad::Activation::kRelu;  // z is the last hidden layer
    mlp_ = ad::Mlp<T>(store, name + ".mlp", spec, seed);
    has_mlp_ = true;
    z_dim = o.hidden.back();
  }
  pose_ = ad::Linear<T>(store, name + ".pose", z_dim, 6 * kNumJoints, true, ad::Init::kZeros, seed);
  betas_ = ad::Linear<T>(store, name + ".betas", z_dim, o.num_betas, true, ad::Init::kZeros, seed);
  transl_ = ad::Linear<T>(store, name + ".transl", z_dim, 3, true, ad::Init::kZeros, seed);
  scale_ = ad::Linear<T>(store, name + ".scale", z_dim, 1, true, ad::Init::kZeros, seed);
  ad::Tensor<T>& pose_bias = store.get(name + ".pose.bias").value;
  for (int j = 0; j < kNumJoints; ++j)
    for (int k = 0; k < 6; ++k) pose_bias[j * 6 + k] = T(kIdentity6d[k]);
  // softplus(b) + ε = 1  ⇔  b = log(e^(1−ε) − 1).
  store.get(name + ".scale.bias").value[0] = T(std::log(std::expm1(1.0 - o.scale_eps)));
}

template <class T>
SmplHeadOutputs<T> SmplHead<T>::forward(ad::Tape<T>& tape, const ad::Var<T>& t, const ad::Var<T>& c,
                                        const ad::Tensor<T>* root_frames) const {
  ad::same_tape("SmplHead", t, c);
  if (t.shape().rank() != 2 || t.shape()[1] != in_dim_)
    ad::shape_error("SmplHead", "tokens", "[P, " + std::to_string(in_dim_) + "]", t.shape());
  const ad::Index P = t.shape()[0];
  if (c.shape() != ad::Shape{P, 3})
    ad::shape_error("SmplHead", "centroids", "[" + std::to_string(P) + ", 3]", c.shape());
  const ad::Var<T> z = has_mlp_ ? mlp_.forward(tape, t) : t;
  SmplHeadOutputs<T> out;
  out.pose6d = pose_.forward(tape, z);
  if (root_frames) {
    if (root_frames->shape() != ad::Shape{P, 9})
      ad::shape_error("SmplHead", "root_frames", "[" + std::to_string(P) + ", 9]", root_frames->shape());
    // Column c of the root's 6D, x_c [P, 3], becomes R̄ x_c: entry k is the dot product of row k of R̄ with x_c.
    std::vector<ad::Var<T>> rows;
    for (int k = 0; k < 3; ++k) {
      ad::Tensor<T> Rk(ad::Shape{P, 3});
      for (ad::Index q = 0; q < P; ++q)
        for (int l = 0; l < 3; ++l) Rk[q * 3 + l] = (*root_frames)[q * 9 + 3 * k + l];
      rows.push_back(tape.constant_copy(Rk.ref()));
    }
    std::vector<ad::Var<T>> cols;
    for (int col = 0; col < 2; ++col) {
      const ad::Var<T> x = ad::slice(out.pose6d, 1, 3 * col, 3 * col + 3);
      for (int k = 0; k < 3; ++k) cols.push_back(ad::sum(x * rows[std::size_t(k)], 1, true));
    }
    cols.push_back(ad::slice(out.pose6d, 1, 6, 6 * kNumJoints));
    out.pose6d = ad::concat(std::span<const ad::Var<T>>(cols), 1);
  }
  out.betas = betas_.forward(tape, z);
  out.transl = c + transl_.forward(tape, z);
  out.scale = ad::softplus(scale_.forward(tape, z)) + T(options_.scale_eps);
  if (options_.shared_scale && P > 1) {  // [P, 1] ⊙ [1, 1]: the geometric mean broadcast to every person
    ad::Tensor<T> ones(ad::Shape{P, 1});
    for (ad::Index q = 0; q < P; ++q) ones[q] = T(1);
    out.scale = tape.constant_copy(ones.ref()) * ad::exp(ad::mean(ad::log(out.scale), 0, true));
  }
  return out;
}

template struct PooledPersons<float>;
template struct PooledPersons<double>;

// ---- root-relative joint term ---------------------------------------------------------------------------------

template <class T>
ad::Var<T> root_relative_joint_loss(const BodyModel<T>& body, const ad::Var<T>& pose6d, const ad::Var<T>& betas,
                                    const ad::Var<T>& scale, const ad::Tensor<T>& root6d, const ad::Tensor<T>& target) {
  const ad::Index Q = root6d.shape().rank() == 2 ? root6d.shape()[0] : -1, J = kNumJoints;
  const std::string q = std::to_string(Q);
  if (Q < 1 || root6d.shape()[1] != 6) throw std::invalid_argument("root_relative_joint_loss: root6d must be [Q, 6]");
  if (pose6d.shape() != ad::Shape{Q, 6 * J})
    ad::shape_error("root_relative_joint_loss", "pose6d", "[" + q + ", 144]", pose6d.shape());
  if (scale.shape() != ad::Shape{Q, 1})
    ad::shape_error("root_relative_joint_loss", "scale", "[" + q + ", 1]", scale.shape());
  if (target.shape() != ad::Shape{Q * J, 3})
    ad::shape_error("root_relative_joint_loss", "target", "[" + std::to_string(Q * J) + ", 3]", target.shape());
  ad::Tape<T>& tape = *pose6d.tape();
  const ad::Var<T> pose = ad::concat({tape.constant_copy(root6d.ref()), ad::slice(pose6d, 1, 6, 6 * J)}, 1);
  const ad::Var<T> joints =
      ad::reshape(body_forward(body, BodyInputs<T>{pose, betas, ad::Var<T>(), scale}).joints, ad::Shape{Q * J, 3});
  std::vector<std::int32_t> pelvis;
  for (ad::Index k = 0; k < Q; ++k)
    for (ad::Index j = 0; j < J; ++j) pelvis.push_back(std::int32_t(k * J));
  const ad::Var<T> d = joints - ad::gather_rows(joints, pelvis) - tape.constant_copy(target.ref());
  return ad::mean(ad::sqrt(ad::sum(ad::square(d), 1, true) + T(1e-8)));
}

namespace {

// Mean over Q persons and `count` joints from `first` of ‖R − R*‖²_F / 8, R decoded from pose6d's 6D blocks.
template <class T>
ad::Var<T> joint_rotation_loss(const char* what, const ad::Var<T>& pose6d, const ad::Tensor<T>& target, int first,
                               int count) {
  const ad::Index Q = target.shape().rank() == 2 ? target.shape()[0] : -1;
  if (Q < 1 || target.shape()[1] != 9 * count)
    throw std::invalid_argument(std::string(what) + ": target must be [Q, " + std::to_string(9 * count) + "]");
  if (pose6d.shape() != ad::Shape{Q, 6 * kNumJoints})
    ad::shape_error(what, "pose6d", "[" + std::to_string(Q) + ", 144]", pose6d.shape());
  ad::Tape<T>& tape = *pose6d.tape();
  const ad::Var<T> six = ad::reshape(ad::slice(pose6d, 1, 6 * first, 6 * (first + count)), ad::Shape{Q * count, 6});
  const ad::Var<T> R = ad::reshape(geom::rot6d_to_matrix(six), ad::Shape{Q, 9 * count});  // [Q, 9·count]
  const ad::Var<T> d = R - tape.constant_copy(target.ref());
  return ad::sum(ad::square(d)) * T(1.0 / (8.0 * double(Q) * double(count)));
}

}  // namespace

template <class T>
ad::Var<T> root_orientation_loss(const ad::Var<T>& pose6d, const ad::Tensor<T>& target) {
  return joint_rotation_loss("root_orientation_loss", pose6d, target, 0, 1);
}

template <class T>
ad::Var<T> body_pose_loss(const ad::Var<T>& pose6d, const ad::Tensor<T>& target) {
  return joint_rotation_loss("body_pose_loss", pose6d, target, 1, kNumJoints - 1);
}

template class PersonPooling<float>;
template class PersonPooling<double>;
template class SmplHead<float>;
template class SmplHead<double>;
template ad::Var<float> root_relative_joint_loss(const BodyModel<float>&, const ad::Var<float>&, const ad::Var<float>&,
                                                 const ad::Var<float>&, const ad::Tensor<float>&,
                                                 const ad::Tensor<float>&);
template ad::Var<double> root_relative_joint_loss(const BodyModel<double>&, const ad::Var<double>&,
                                                  const ad::Var<double>&, const ad::Var<double>&,
                                                  const ad::Tensor<double>&, const ad::Tensor<double>&);

template ad::Var<float> root_orientation_loss(const ad::Var<float>&, const ad::Tensor<float>&);
template ad::Var<double> root_orientation_loss(const ad::Var<double>&, const ad::Tensor<double>&);
template ad::Var<float> body_pose_loss(const ad::Var<float>&, const ad::Tensor<float>&);
template ad::Var<double> body_pose_loss(const ad::Var<double>&, const ad::Tensor<double>&);

}  // namespace mvhr::smpl
