#include "geom/rotation.h"

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <string>

#include "autodiff/op_helpers.h"
#include "autodiff/parallel.h"

namespace mvhr::geom {

using ad::Index;

// ---- plain double ---------------------------------------------------------------------------------------------

Eigen::Matrix3d hat(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

Eigen::Vector3d vee(const Eigen::Matrix3d& M) {
  return 0.5 * Eigen::Vector3d(M(2, 1) - M(1, 2), M(0, 2) - M(2, 0), M(1, 0) - M(0, 1));
}

Eigen::Matrix3d quat_to_matrix(const Eigen::Vector4d& q) {
  const double n = std::max(q.norm(), 1e-12);
  const double w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
  Eigen::Matrix3d R;
  R << 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),  //
      2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),   //
      2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y);
  return R;
}

Eigen::Vector4d matrix_to_quat(const Eigen::Matrix3d& R) {
  // Shepperd: pick the largest of 4w², 4x², 4y², 4z² to divide by.
  const double tr = R.trace();
  Eigen::Vector4d q;
  if (tr >= R(0, 0) && tr >= R(1, 1) && tr >= R(2, 2)) {
    const double w = 0.5 * std::sqrt(std::max(0.0, 1 + tr)), s = 0.25 / w;
    q << w, (R(2, 1) - R(1, 2)) * s, (R(0, 2) - R(2, 0)) * s, (R(1, 0) - R(0, 1)) * s;
  } else if (R(0, 0) >= R(1, 1) && R(0, 0) >= R(2, 2)) {
    const double x = 0.5 * std::sqrt(std::max(0.0, 1 + R(0, 0) - R(1, 1) - R(2, 2))), s = 0.25 / x;
    q << (R(2, 1) - R(1, 2)) * s, x, (R(0, 1) + R(1, 0)) * s, (R(0, 2) + R(2, 0)) * s;
  } else if (R(1, 1) >= R(2, 2)) {
    const double y = 0.5 * std::sqrt(std::max(0.0, 1 - R(0, 0) + R(1, 1) - R(2, 2))), s = 0.25 / y;
    q << (R(0, 2) - R(2, 0)) * s, (R(0, 1) + R(1, 0)) * s, y, (R(1, 2) + R(2, 1)) * s;
  } else {
    const double z = 0.5 * std::sqrt(std::max(0.0, 1 - R(0, 0) - R(1, 1) + R(2, 2))), s = 0.25 / z;
    q << (R(1, 0) - R(0, 1)) * s, (R(0, 2) + R(2, 0)) * s, (R(1, 2) + R(2, 1)) * s, z;
  }
  if (q[0] < 0) q = -q;
  return q.normalized();
}

Eigen::Matrix3d axis_angle_to_matrix(const Eigen::Vector3d& r) {
  const double th2 = r.squaredNorm();
  double a, b;        // sin θ / θ and (1 − cos θ) / θ²
  if (th2 < 1e-10) {  // θ < 1e-5: the series' next terms are below 1e-21
    a = 1 - th2 / 6;
    b = 0.5 - th2 / 24;
  } else {
    const double th = std::sqrt(th2), s = std::sin(0.5 * th);
    a = std::sin(th) / th;
    b = 2 * s * s / th2;  // 1 − cos θ = 2 sin²(θ/2), no cancellation
  }
  const Eigen::Matrix3d K = hat(r);
  return Eigen::Matrix3d::Identity() + a * K + b * K * K;
}

Eigen::Matrix3d axis_angle_to_matrix_smplx(const Eigen::Vector3d& r) {
  const double angle = (r + Eigen::Vector3d::Constant(1e-8)).norm();
  const Eigen::Vector3d k = r / angle;
  const Eigen::Matrix3d K = hat(k);
  return Eigen::Matrix3d::Identity() + std::sin(angle) * K + (1 - std::cos(angle)) * K * K;
}

Eigen::Vector3d matrix_to_axis_angle(const Eigen::Matrix3d& R) {
  const Eigen::Vector4d q = matrix_to_quat(R);  // w ≥ 0
  const Eigen::Vector3d v = q.tail<3>();
  const double n = v.norm();
  if (n == 0) return Eigen::Vector3d::Zero();
  const double theta = 2 * std::atan2(n, q[0]);  // in [0, π]
  return v * (theta / n);
}

Vector6d matrix_to_rot6d(const Eigen::Matrix3d& R) {
  Vector6d x;
  x << R(0, 0), R(1, 0), R(2, 0), R(0, 1), R(1, 1), R(2, 1);
  return x;
}

Eigen::Matrix3d rot6d_to_matrix(const Vector6d& x) {
  const Eigen::Vector3d a1 = x.head<3>(), a2 = x.tail<3>();
  const Eigen::Vector3d b1 = a1 / std::max(a1.norm(), 1e-12);
  const Eigen::Vector3d u2 = a2 - b1.dot(a2) * b1;
  const Eigen::Vector3d b2 = u2 / std::max(u2.norm(), 1e-12);
  Eigen::Matrix3d R;
  R.col(0) = b1;
  R.col(1) = b2;
  R.col(2) = b1.cross(b2);
  return R;
}

double rotation_angle(const Eigen::Matrix3d& R) {
  const Eigen::Vector4d q = matrix_to_quat(R);
  return 2 * std::atan2(q.tail<3>().norm(), std::abs(q[0]));
}

double rotation_angle_between(const Eigen::Matrix3d& A, const Eigen::Matrix3d& B) {
  return rotation_angle(A.transpose() * B);
}

Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& M) {
  if (M.isZero(0)) return Eigen::Matrix3d::Identity();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  D(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
  return svd.matrixU() * D * svd.matrixV().transpose();
}

// ---- autodiff ops ---------------------------------------------------------------------------------------------
namespace {

template <class T>
using Mat3 = Eigen::Matrix<T, 3, 3, Eigen::RowMajor>;
template <class T>
using Vec3 = Eigen::Matrix<T, 3, 1>;

// Normalisation y = x / max(‖x‖, eps), as torch's F.normalize.
template <class T>
constexpr T kNormEps = T(1e-12);

// Rows processed together by the structure-of-arrays kernels: one 32-byte (AVX2) vector. (64-byte arrays make
// Eigen use AVX-512 masked intrinsics, which trip GCC 12's -Wmaybe-uninitialized false positive, bug 105593.)
template <class T>
constexpr int kLanes = int(32 / sizeof(T));
template <class T>
using Lane = Eigen::Array<T, kLanes<T>, 1>;

// Kernels that also have structure-of-arrays versions (forward_block / backward_block on kLanes rows).
template <class K>
concept HasBlock = K::kHasBlock;

// One rotation per row: IN inputs → OUT outputs. Each kernel has forward(x, y) and backward(x, y, dy, dx).
struct QuatKernel {
  static constexpr int kIn = 4, kOut = 9, kCost = 60;
  static constexpr const char* kName = "quat_to_matrix";
  static constexpr const char* kArg = "q";

  template <class T>
  static void forward(const T* q, T* R) {
    const T n = std::max(std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]), kNormEps<T>);
    const T w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
    R[0] = T(1) - T(2) * (y * y + z * z);
    R[1] = T(2) * (x * y - w * z);
    R[2] = T(2) * (x * z + w * y);
    R[3] = T(2) * (x * y + w * z);
    R[4] = T(1) - T(2) * (x * x + z * z);
    R[5] = T(2) * (y * z - w * x);
    R[6] = T(2) * (x * z - w * y);
    R[7] = T(2) * (y * z + w * x);
    R[8] = T(1) - T(2) * (x * x + y * y);
  }
  // dR/du of the polynomial above (u = q/‖q‖), then through the normalisation.
  template <class T>
  static void backward(const T* q, const T*, const T* G, T* dq) {
    const T n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    const T ne = std::max(n, kNormEps<T>);
    const T w = q[0] / ne, x = q[1] / ne, y = q[2] / ne, z = q[3] / ne;
    const T dw = T(2) * (-z * G[1] + y * G[2] + z * G[3] - x * G[5] - y * G[6] + x * G[7]);
    const T dx =
        T(2) * (y * G[1] + z * G[2] + y * G[3] - T(2) * x * G[4] - w * G[5] + z * G[6] + w * G[7] - T(2) * x * G[8]);
    const T dy =
        T(2) * (-T(2) * y * G[0] + x * G[1] + w * G[2] + x * G[3] + z * G[5] - w * G[6] + z * G[7] - T(2) * y * G[8]);
    const T dz =
        T(2) * (-T(2) * z * G[0] - w * G[1] + x * G[2] + w * G[3] - T(2) * z * G[4] + y * G[5] + x * G[6] + y * G[7]);
    if (n > kNormEps<T>) {
      const T dot = w * dw + x * dx + y * dy + z * dz;
      dq[0] = (dw - w * dot) / n;
      dq[1] = (dx - x * dot) / n;
      dq[2] = (dy - y * dot) / n;
      dq[3] = (dz - z * dot) / n;
    } else {
      dq[0] = dw / kNormEps<T>;
      dq[1] = dx / kNormEps<T>;
      dq[2] = dy / kNormEps<T>;
      dq[3] = dz / kNormEps<T>;
    }
  }
};

struct AxisAngleKernel {
  static constexpr int kIn = 3, kOut = 9, kCost = 120;
  static constexpr const char* kName = "axis_angle_to_matrix";
  static constexpr const char* kArg = "r";

  template <class T>
  static Mat3<T> hat_t(const Vec3<T>& k) {
    Mat3<T> K;
    K << T(0), -k.z(), k.y(), k.z(), T(0), -k.x(), -k.y(), k.x(), T(0);
    return K;
  }
  template <class T>
  static void forward(const T* r, T* out) {
    const Vec3<T> rv(r[0], r[1], r[2]);
    const T theta = (rv + Vec3<T>::Constant(T(1e-8))).norm();
    const Mat3<T> K = hat_t<T>(rv / theta);
    Eigen::Map<Mat3<T>> R(out);
    R = Mat3<T>::Identity() + std::sin(theta) * K + (T(1) - std::cos(theta)) * (K * K);
  }
  template <class T>
  static void backward(const T* r, const T*, const T* dR, T* dr) {
    const Vec3<T> rv(r[0], r[1], r[2]);
    const Vec3<T> a = rv + Vec3<T>::Constant(T(1e-8));
    const T theta = a.norm();
    const Vec3<T> k = rv / theta;
    const Mat3<T> K = hat_t<T>(k);
    const Eigen::Map<const Mat3<T>> G(dR);
    const T s = std::sin(theta), c = std::cos(theta);
    T dtheta = c * G.cwiseProduct(K).sum() + s * G.cwiseProduct(K * K).sum();
    const Mat3<T> dK = s * G + (T(1) - c) * (G * K.transpose() + K.transpose() * G);
    const Vec3<T> dk(dK(2, 1) - dK(1, 2), dK(0, 2) - dK(2, 0), dK(1, 0) - dK(0, 1));
    dtheta -= dk.dot(k) / theta;  // k = r/θ: ∂k/∂θ = −r/θ² = −k/θ
    Eigen::Map<Vec3<T>> dr_map(dr);
    dr_map = dk / theta + dtheta * a / theta;
  }
};

// Written in plain branch-free scalars (no Eigen temporaries) so the row loops vectorise across rows.
struct Rot6dKernel {
  static constexpr int kIn = 6, kOut = 9, kCost = 100;
  static constexpr const char* kName = "rot6d_to_matrix";
  static constexpr const char* kArg = "x";

  template <class T>
  static void forward(const T* x, T* R) {
    const T a1x = x[0], a1y = x[1], a1z = x[2], a2x = x[3], a2y = x[4], a2z = x[5];
    const T i1 = T(1) / std::max(std::sqrt(a1x * a1x + a1y * a1y + a1z * a1z), kNormEps<T>);
    const T b1x = a1x * i1, b1y = a1y * i1, b1z = a1z * i1;
    const T d = b1x * a2x + b1y * a2y + b1z * a2z;
    const T ux = a2x - d * b1x, uy = a2y - d * b1y, uz = a2z - d * b1z;
    const T i2 = T(1) / std::max(std::sqrt(ux * ux + uy * uy + uz * uz), kNormEps<T>);
    const T b2x = ux * i2, b2y = uy * i2, b2z = uz * i2;
    R[0] = b1x, R[1] = b2x, R[2] = b1y * b2z - b1z * b2y;
    R[3] = b1y, R[4] = b2y, R[5] = b1z * b2x - b1x * b2z;
    R[6] = b1z, R[7] = b2z, R[8] = b1x * b2y - b1y * b2x;
  }
  // Reads b1, b2 back from the output R (its columns 0 and 1) instead of recomputing them; the norms follow
  // without square roots: ‖a1‖ = b1·a1 and ‖u2‖ = b2·u2 = b2·a2 (b2 ⟂ b1). In the degenerate case ‖a‖ ≤ eps
  // these dot products are ‖a‖²/eps < eps, so the eps branch of the normalisation's VJP is still taken.
  template <class T>
  static void backward(const T* x, const T* R, const T* G, T* dx) {
    const T a1x = x[0], a1y = x[1], a1z = x[2], a2x = x[3], a2y = x[4], a2z = x[5];
    const T b1x = R[0], b1y = R[3], b1z = R[6], b2x = R[1], b2y = R[4], b2z = R[7];
    const T n1 = b1x * a1x + b1y * a1y + b1z * a1z;
    const T n2 = b2x * a2x + b2y * a2y + b2z * a2z;
    const T d12 = b1x * a2x + b1y * a2y + b1z * a2z;
    const T g3x = G[2], g3y = G[5], g3z = G[8];
    // b3 = b1 × b2: db1 += b2 × g3, db2 += g3 × b1.
    T db1x = G[0] + (b2y * g3z - b2z * g3y), db1y = G[3] + (b2z * g3x - b2x * g3z),
      db1z = G[6] + (b2x * g3y - b2y * g3x);
    const T db2x = G[1] + (g3y * b1z - g3z * b1y), db2y = G[4] + (g3z * b1x - g3x * b1z),
            db2z = G[7] + (g3x * b1y - g3y * b1x);
    // b2 = normalize(u2): du2 = (db2 − b2 (b2·db2)) / ‖u2‖ (or db2 / eps when ‖u2‖ ≤ eps).
    const bool ok2 = n2 > kNormEps<T>;
    const T f2 = T(1) / (ok2 ? n2 : kNormEps<T>);
    const T p2 = ok2 ? b2x * db2x + b2y * db2y + b2z * db2z : T(0);
    const T du2x = (db2x - b2x * p2) * f2, du2y = (db2y - b2y * p2) * f2, du2z = (db2z - b2z * p2) * f2;
    // u2 = a2 − (b1·a2) b1.
    const T t = b1x * du2x + b1y * du2y + b1z * du2z;
    dx[3] = du2x - b1x * t;
    dx[4] = du2y - b1y * t;
    dx[5] = du2z - b1z * t;
    db1x -= d12 * du2x + t * a2x;
    db1y -= d12 * du2y + t * a2y;
    db1z -= d12 * du2z + t * a2z;
    // b1 = normalize(a1).
    const bool ok1 = n1 > kNormEps<T>;
    const T f1 = T(1) / (ok1 ? n1 : kNormEps<T>);
    const T p1 = ok1 ? b1x * db1x + b1y * db1y + b1z * db1z : T(0);
    dx[0] = (db1x - b1x * p1) * f1;
    dx[1] = (db1y - b1y * p1) * f1;
    dx[2] = (db1z - b1z * p1) * f1;
  }

  // The same two functions on kLanes<T> rows at once, in structure-of-arrays form (one Eigen array per
  // component), so Eigen's packet math vectorises across rows, sqrt, division and selects included.
  static constexpr bool kHasBlock = true;
  template <class T>
  static void forward_block(const T* x, T* R) {
    constexpr int W = kLanes<T>;
    Lane<T> a[6];
    for (int l = 0; l < W; ++l)
      for (int k = 0; k < 6; ++k) a[k][l] = x[6 * l + k];
    const Lane<T> i1 = (a[0].square() + a[1].square() + a[2].square()).sqrt().max(kNormEps<T>).inverse();
    const Lane<T> b1x = a[0] * i1, b1y = a[1] * i1, b1z = a[2] * i1;
    const Lane<T> d = b1x * a[3] + b1y * a[4] + b1z * a[5];
    const Lane<T> ux = a[3] - d * b1x, uy = a[4] - d * b1y, uz = a[5] - d * b1z;
    const Lane<T> i2 = (ux.square() + uy.square() + uz.square()).sqrt().max(kNormEps<T>).inverse();
    const Lane<T> b2x = ux * i2, b2y = uy * i2, b2z = uz * i2;
    const Lane<T> out[9] = {b1x, b2x, b1y * b2z - b1z * b2y, b1y, b2y, b1z * b2x - b1x * b2z,
                            b1z, b2z, b1x * b2y - b1y * b2x};
    for (int l = 0; l < W; ++l)
      for (int k = 0; k < 9; ++k) R[9 * l + k] = out[k][l];
  }
  template <class T>
  static void backward_block(const T* x, const T* R, const T* G, T* dx, bool fresh) {
    constexpr int W = kLanes<T>;
    Lane<T> a[6], b[6], g[9];
    for (int l = 0; l < W; ++l) {
      for (int k = 0; k < 6; ++k) a[k][l] = x[6 * l + k];
      for (int k = 0; k < 3; ++k) {
        b[k][l] = R[9 * l + 3 * k];          // b1
        b[3 + k][l] = R[9 * l + 3 * k + 1];  // b2
      }
      for (int k = 0; k < 9; ++k) g[k][l] = G[9 * l + k];
    }
    const Lane<T>&b1x = b[0], &b1y = b[1], &b1z = b[2], &b2x = b[3], &b2y = b[4], &b2z = b[5];
    const Lane<T> n1 = b1x * a[0] + b1y * a[1] + b1z * a[2];
    const Lane<T> n2 = b2x * a[3] + b2y * a[4] + b2z * a[5];
    const Lane<T> d12 = b1x * a[3] + b1y * a[4] + b1z * a[5];
    const Lane<T>&g3x = g[2], &g3y = g[5], &g3z = g[8];
    Lane<T> db1x = g[0] + (b2y * g3z - b2z * g3y), db1y = g[3] + (b2z * g3x - b2x * g3z),
            db1z = g[6] + (b2x * g3y - b2y * g3x);
    const Lane<T> db2x = g[1] + (g3y * b1z - g3z * b1y), db2y = g[4] + (g3z * b1x - g3x * b1z),
                  db2z = g[7] + (g3x * b1y - g3y * b1x);
    const auto ok2 = n2 > kNormEps<T>;
    const Lane<T> f2 = ok2.select(n2, Lane<T>::Constant(kNormEps<T>)).inverse();
    const Lane<T> p2 = ok2.select(b2x * db2x + b2y * db2y + b2z * db2z, Lane<T>::Zero());
    const Lane<T> du2x = (db2x - b2x * p2) * f2, du2y = (db2y - b2y * p2) * f2, du2z = (db2z - b2z * p2) * f2;
    const Lane<T> t = b1x * du2x + b1y * du2y + b1z * du2z;
    db1x -= d12 * du2x + t * a[3];
    db1y -= d12 * du2y + t * a[4];
    db1z -= d12 * du2z + t * a[5];
    const auto ok1 = n1 > kNormEps<T>;
    const Lane<T> f1 = ok1.select(n1, Lane<T>::Constant(kNormEps<T>)).inverse();
    const Lane<T> p1 = ok1.select(b1x * db1x + b1y * db1y + b1z * db1z, Lane<T>::Zero());
    const Lane<T> out[6] = {(db1x - b1x * p1) * f1, (db1y - b1y * p1) * f1, (db1z - b1z * p1) * f1,
                            du2x - b1x * t,         du2y - b1y * t,         du2z - b1z * t};
    for (int l = 0; l < W; ++l)
      for (int k = 0; k < 6; ++k) dx[6 * l + k] = fresh ? out[k][l] : dx[6 * l + k] + out[k][l];
  }
};

struct ToRot6dKernel {
  static constexpr int kIn = 9, kOut = 6, kCost = 6;
  static constexpr const char* kName = "matrix_to_rot6d";
  static constexpr const char* kArg = "R";
  static constexpr int kSrc[6] = {0, 3, 6, 1, 4, 7};  // out[k] = R[kSrc[k]]

  template <class T>
  static void forward(const T* R, T* x) {
    for (int k = 0; k < 6; ++k) x[k] = R[kSrc[k]];
  }
  template <class T>
  static void backward(const T*, const T*, const T* dx, T* dR) {
    for (int k = 0; k < 9; ++k) dR[k] = T(0);
    for (int k = 0; k < 6; ++k) dR[kSrc[k]] = dx[k];
  }
};

// Calls f(i, full) over rows [0, n) in groups of kLanes<T> (kernels with block versions) or single rows:
// f(first_row, true) for a full group, f(row, false) for each row of the last, partial group. Which rows go
// through the block path depends only on n, never on the thread count, so results are reproducible.
template <class T, class K, class F>
void for_row_groups(Index n, F&& f) {
  constexpr Index W = HasBlock<K> ? kLanes<T> : 1;
  const Index full = n / W;
  ad::parallel_for(full + (n % W != 0), W * K::kCost, [&](Index g0, Index g1) {
    for (Index g = g0; g < g1; ++g) {
      if (g < full) {
        f(g * W, W > 1);
      } else {
        for (Index i = g * W; i < n; ++i) f(i, false);
      }
    }
  });
}

template <class T, class K>
class RowCtx final : public ad::BackwardCtx<T> {
 public:
  explicit RowCtx(int x) : x_(x) {}
  void backward(ad::Tape<T>& tape, int out) override {
    ad::GradSlot<T> gx = tape.grad_slot(x_);
    if (!gx) return;
    const T* x = tape.value(x_).data();
    const T* y = tape.value(out).data();
    const T* dy = tape.grad(out).data();
    T* g = gx.ref.data();
    const bool fresh = gx.fresh;
    const Index n = gx.ref.rows();
    for_row_groups<T, K>(n, [x, y, dy, g, fresh](Index i, bool full) {
      if constexpr (HasBlock<K>) {
        if (full) {
          K::backward_block(x + i * K::kIn, y + i * K::kOut, dy + i * K::kOut, g + i * K::kIn, fresh);
          return;
        }
      }
      T d[K::kIn];
      K::backward(x + i * K::kIn, y + i * K::kOut, dy + i * K::kOut, d);
      T* gi = g + i * K::kIn;
      for (int k = 0; k < K::kIn; ++k) gi[k] = fresh ? d[k] : gi[k] + d[k];
    });
  }
  const char* name() const override { return K::kName; }

 private:
  int x_;
};

template <class T, class K>
ad::Var<T> row_op(const ad::Var<T>& x) {
  ad::Tape<T>& tape = ad::one_tape(K::kName, x);
  const ad::Shape& s = x.shape();
  if (s.rank() != 2 || s[1] != K::kIn || s[0] < 1)
    ad::shape_error(K::kName, K::kArg, "[N, " + std::to_string(K::kIn) + "]", s);
  const Index n = s[0];
  ad::TensorRef<T> y = tape.alloc(ad::Shape{n, K::kOut});
  const T* xp = x.value().data();
  T* yp = y.data();
  for_row_groups<T, K>(n, [xp, yp](Index i, bool full) {
    if constexpr (HasBlock<K>) {
      if (full) {
        K::forward_block(xp + i * K::kIn, yp + i * K::kOut);
        return;
      }
    }
    K::forward(xp + i * K::kIn, yp + i * K::kOut);
  });
  return tape.template record<RowCtx<T, K>>(y, {&x}, x.id());
}

}  // namespace

template <class T>
ad::Var<T> quat_to_matrix(const ad::Var<T>& q) {
  return row_op<T, QuatKernel>(q);
}
template <class T>
ad::Var<T> axis_angle_to_matrix(const ad::Var<T>& r) {
  return row_op<T, AxisAngleKernel>(r);
}
template <class T>
ad::Var<T> rot6d_to_matrix(const ad::Var<T>& x) {
  return row_op<T, Rot6dKernel>(x);
}
template <class T>
ad::Var<T> matrix_to_rot6d(const ad::Var<T>& R) {
  return row_op<T, ToRot6dKernel>(R);
}

#define MVHR_INSTANTIATE(T)                                    \
  template ad::Var<T> quat_to_matrix(const ad::Var<T>&);       \
  template ad::Var<T> axis_angle_to_matrix(const ad::Var<T>&); \
  template ad::Var<T> rot6d_to_matrix(const ad::Var<T>&);      \
  template ad::Var<T> matrix_to_rot6d(const ad::Var<T>&);
MVHR_INSTANTIATE(float)
MVHR_INSTANTIATE(double)
#undef MVHR_INSTANTIATE

}  // namespace mvhr::geom
