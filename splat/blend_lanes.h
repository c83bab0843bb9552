// Internal to splat/ (not public API): the SIMD lane helpers the blend forward and backward share.
//
// Shared so that both make the same per-pixel decisions: one tile row (16 pixels) as one SIMD vector, box lanes, row
// offsets and α per row step.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <cstring>

#include "splat/frame.h"
#include "splat/lanes.h"

namespace mvhr::splat::detail {

// The tile lists visit Gaussians in depth order, i.e. scattered in memory: fetch a few ahead.
constexpr int kPrefetch = 4;
template <class T>
inline void prefetch_gaussian(const Frame<T>& f, std::int32_t g) {
  __builtin_prefetch(&f.proj[std::size_t(g)]);
  __builtin_prefetch(f.colours.data() + Index(g) * 4);
  if (f.F > 0) __builtin_prefetch(f.feat + Index(g) * f.F);
}

// ---- Lanes: one tile row (16 pixels) as one SIMD vector -----------------------------------------------------------
// splat/lanes.h: 16 lanes as whole native vectors (one AVX-512 register per row in float, two AVX2 ones, …); the
// same code runs for float and double. Comparisons give integer masks (all ones / zero per lane) that
// lanes::select takes.
template <class T>
using Lanes = lanes::Vec<T, kTileSize>;  // [16] T
template <class T>
using Mask = lanes::MaskOf<Lanes<T>>;  // [16] integers of T's width: masks, counters, list positions
template <class T>
struct LaneTypes {
  using Int = lanes::IntOf<T>;
};

// exp per lane with Eigen's vectorised exp (≈ 1 ulp).
template <class T>
[[gnu::always_inline]] inline Lanes<T> exp_lanes(const Lanes<T>& x) {
  using A = Eigen::Array<T, kTileSize, 1>;
  A a;
  std::memcpy(a.data(), &x, sizeof(x));
  const A r = a.exp();
  return lanes::load<Lanes<T>>(r.data());
}

// Two lane layouts of a box row step. Full: lane l is column l of tile row r. Paired (boxes at most 8 wide): lanes
// 0..7 are columns s..s+7 of row r and lanes 8..15 the same columns of row r + 1, so a narrow box takes half the
// steps. Tile-row arrays are [rows, 16] row-major; p points at row r, column s (s = 0 when full).
template <bool kPair, class V, class S>
[[gnu::always_inline]] inline V load_rows(const S* p) {
  if constexpr (!kPair) {
    return lanes::load<V>(p);
  } else {
    using H = lanes::HalfOf<V>;
    return lanes::concat(lanes::load<H>(p), lanes::load<H>(p + kTileSize));
  }
}
template <bool kPair, class V, class S>
[[gnu::always_inline]] inline void store_rows(S* p, const V& v) {
  if constexpr (!kPair) {
    lanes::store(p, v);
  } else {
    lanes::store(p, lanes::lower(v));
    lanes::store(p + kTileSize, lanes::upper(v));
  }
}

// Where the lanes of one intersection's row steps fall: the box columns lo..hi of the tile, xa = ox + lo.
template <class T>
struct BoxLanes {
  Lanes<T> dx;     // mx − (xa + 0.5) − j for the lane's box column j = column − lo
  Mask<T> in_box;  // lo ≤ column ≤ hi
  int s = 0;       // first column (paired layout)
};
template <class T, bool kPair>
[[gnu::always_inline]] inline BoxLanes<T> box_lanes(const Proj<T>& P, int xa, int lo, int hi) {
  using Int = typename LaneTypes<T>::Int;
  BoxLanes<T> b;
  Mask<T> column = lanes::iota<Mask<T>>();
  if constexpr (kPair) {
    b.s = std::min(lo, kTileSize / 2);
    column = (column & Int(kTileSize / 2 - 1)) + Int(b.s);
  }
  T cols[kTileSize];
  for (int l = 0; l < kTileSize; ++l) cols[l] = T(column[l]);
  const Lanes<T> fcol = lanes::load<Lanes<T>>(cols);
  b.dx = (P.mx - (T(xa) + T(0.5))) - (fcol - T(lo));
  b.in_box = (column >= Int(lo)) & (column <= Int(hi));
  return b;
}
// The row offsets of a step: dy = my − (y + 0.5) for row y and, paired, for row y + 1 (else the same).
template <class T>
struct RowDy {
  T dy0, dy1;
  Lanes<T> lanes() const {  // per lane
    const Lanes<T> zero{};
    return lanes::select(lanes::iota<Mask<T>>() < kTileSize / 2, zero + dy0, zero + dy1);
  }
};
template <class T, bool kPair>
[[gnu::always_inline]] inline RowDy<T> row_dy(const Proj<T>& P, int y) {
  const T dy0 = P.my - (T(y) + T(0.5));
  return {dy0, kPair ? P.my - (T(y + 1) + T(0.5)) : dy0};
}

// One row step of one intersection: σ = ½ dᵀ Σ'⁻¹ d per lane (d = (dx, dy)). Gives vis = exp(−σ) and
// al = min(0.99, o·vis) where the lane is in the box, σ ≥ 0, σ ≤ σ_max and α ≥ 1/255, else al = 0. Returns false
// (and leaves al, vis unset) when no lane can pass, so the caller skips the step before the exp. Forward and
// backward call the same code with the same layout, so they make the same decisions. (The dy terms are formed in
// scalars per row, so a pixel's σ rounds the same in both layouts.)
template <class T>
[[gnu::always_inline]] inline bool row_alpha(const Proj<T>& P, const BoxLanes<T>& B, const RowDy<T>& dy, Lanes<T>& al,
                                             Lanes<T>& vis) {
  const T hca = T(0.5) * P.ca;
  const T bdy0 = P.cb * dy.dy0, cdy0 = T(0.5) * P.cc * dy.dy0 * dy.dy0;
  const T bdy1 = P.cb * dy.dy1, cdy1 = T(0.5) * P.cc * dy.dy1 * dy.dy1;
  const Lanes<T> zero{};
  const Mask<T> first = lanes::iota<Mask<T>>() < kTileSize / 2;
  const Lanes<T> bdy = lanes::select(first, zero + bdy0, zero + bdy1),
                 cdy = lanes::select(first, zero + cdy0, zero + cdy1);
  const Lanes<T> sigma = (hca * B.dx + bdy) * B.dx + cdy;
  const Mask<T> ok = B.in_box & (sigma >= T(0)) & (sigma <= P.sigma_max);
  if (!lanes::any(ok)) return false;
  vis = exp_lanes<T>(-lanes::select(sigma > zero, sigma, zero));
  const Lanes<T> a = P.op * vis;
  const Lanes<T> ac = lanes::select(a < T(kAlphaMax), a, zero + T(kAlphaMax));
  al = lanes::select(ok & (ac >= T(kAlphaMin)), ac, zero);
  return true;
}

}  // namespace mvhr::splat::detail
