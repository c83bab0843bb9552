// Real spherical harmonics of degree 0–3 with the 3DGS constants and basis order, and their direction gradients.
#pragma once

namespace mvhr::splat {

inline constexpr double kShC0 = 0.28209479177387814;
inline constexpr double kShC1 = 0.4886025119029199;
inline constexpr double kShC2[5] = {1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792,
                                    0.5462742152960396};
inline constexpr double kShC3[7] = {-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
                                    -0.4570457994644658, 1.445305721320277, -0.5900435899266435};

// Number of coefficients per channel for a degree: (d+1)².
constexpr int sh_coeffs(int degree) { return (degree + 1) * (degree + 1); }

// b[0..K) = the basis at unit direction (x, y, z) for `degree`; when db is non-null, db[3k..3k+2] = ∇b_k
// (the gradient with respect to an unconstrained (x, y, z), to be projected for the normalisation by the caller).
template <class T>
inline void sh_basis(int degree, T x, T y, T z, T* b, T* db) {
  b[0] = T(kShC0);
  if (db) db[0] = db[1] = db[2] = T(0);
  if (degree < 1) return;
  const T c1 = T(kShC1);
  b[1] = -c1 * y;  // ∇ = (0, −C1, 0)
  b[2] = c1 * z;   // ∇ = (0, 0, C1)
  b[3] = -c1 * x;  // ∇ = (−C1, 0, 0)
  if (db) {
    const T g[9] = {0, -c1, 0, 0, 0, c1, -c1, 0, 0};
    for (int k = 0; k < 9; ++k) db[3 + k] = g[k];
  }
  if (degree < 2) return;
  const T xx = x * x, yy = y * y, zz = z * z, xy = x * y, yz = y * z, xz = x * z;
  const T a0 = T(kShC2[0]), a1 = T(kShC2[1]), a2 = T(kShC2[2]), a3 = T(kShC2[3]), a4 = T(kShC2[4]);
  b[4] = a0 * xy;
  b[5] = a1 * yz;
  b[6] = a2 * (T(2) * zz - xx - yy);
  b[7] = a3 * xz;
  b[8] = a4 * (xx - yy);
  if (db) {
    const T g[15] = {a0 * y,
                     a0 * x,
                     0,  // xy
                     0,
                     a1 * z,
                     a1 * y,  // yz
                     -T(2) * a2 * x,
                     -T(2) * a2 * y,
                     T(4) * a2 * z,  // 2zz − xx − yy
                     a3 * z,
                     0,
                     a3 * x,  // xz
                     T(2) * a4 * x,
                     -T(2) * a4 * y,
                     0};  // xx − yy
    for (int k = 0; k < 15; ++k) db[12 + k] = g[k];
  }
  if (degree < 3) return;
  const T e0 = T(kShC3[0]), e1 = T(kShC3[1]), e2 = T(kShC3[2]), e3 = T(kShC3[3]), e4 = T(kShC3[4]), e5 = T(kShC3[5]),
          e6 = T(kShC3[6]);
  b[9] = e0 * y * (T(3) * xx - yy);
  b[10] = e1 * xy * z;
  b[11] = e2 * y * (T(4) * zz - xx - yy);
  b[12] = e3 * z * (T(2) * zz - T(3) * xx - T(3) * yy);
  b[13] = e4 * x * (T(4) * zz - xx - yy);
  b[14] = e5 * z * (xx - yy);
  b[15] = e6 * x * (xx - T(3) * yy);
  if (db) {
    const T g[21] = {T(6) * e0 * xy,
                     e0 * (T(3) * xx - T(3) * yy),
                     0,  // y(3xx − yy)
                     e1 * yz,
                     e1 * xz,
                     e1 * xy,  // xyz
                     -T(2) * e2 * xy,
                     e2 * (T(4) * zz - xx - T(3) * yy),
                     T(8) * e2 * yz,  // y(4zz − xx − yy)
                     -T(6) * e3 * xz,
                     -T(6) * e3 * yz,
                     e3 * (T(6) * zz - T(3) * xx - T(3) * yy),
                     e4 * (T(4) * zz - T(3) * xx - yy),
                     -T(2) * e4 * xy,
                     T(8) * e4 * xz,
                     T(2) * e5 * xz,
                     -T(2) * e5 * yz,
                     e5 * (xx - yy),
                     e6 * (T(3) * xx - T(3) * yy),
                     -T(6) * e6 * xy,
                     0};
    for (int k = 0; k < 21; ++k) db[27 + k] = g[k];
  }
}

}  // namespace mvhr::splat
