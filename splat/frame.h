// Internal to splat/ (not public API): the per-call state the rasterizer's stages share.
//
// The camera as the kernels see it, the borrowed inputs, the projected Gaussians and the tile lists, and arrays in
// the tape's arena.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <span>

#include "autodiff/tape.h"
#include "geom/perturbed_extrinsics.h"
#include "splat/rasterize.h"

namespace mvhr::splat::detail {

using ad::Index;
using Mat3d = Eigen::Matrix3d;
using Vec3d = Eigen::Vector3d;
template <class T>
using M3 = Eigen::Matrix<T, 3, 3>;
template <class T>
using V3 = Eigen::Matrix<T, 3, 1>;

inline constexpr int kTilePixels = kTileSize * kTileSize;

// Gradient slot per intersection, written by the blend backward and summed per Gaussian by the projection VJP:
// dmx, dmy, dca, dcb, dcc, dop, dcol[D].
inline constexpr int kSlotGeom = 6;

// The camera as the kernels see it: the effective extrinsics (and their VJP to δ) and the camera centre.
struct CamParams {
  int width = 0, height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  geom::PerturbedExtrinsics extrinsics;  // R = R_δ R0, t = R_δ t0 + J_l ρ (R0, t0 without δ)
  Vec3d center;                          // −Rᵀt
};

// Borrowed input values (rows per Gaussian).
template <class T>
struct Inputs {
  Index n = 0;
  int K = 1, degree = 0, F = 0, D = 4;  // D = rendered channels: 3 + F + 1 (depth)
  const T *means = nullptr, *log_scales = nullptr, *quats = nullptr, *opac = nullptr, *sh = nullptr, *feat = nullptr;
};

// One projected Gaussian. x0 > x1 marks a culled one.
template <class T>
struct Proj {
  T mx, my;      // mean2d
  T ca, cb, cc;  // conic [[ca, cb], [cb, cc]] = Σ'⁻¹
  T op;          // effective opacity (× compensation)
  T sigma_max;   // ln(255·op) + slack: beyond it α < 1/255 for sure
  T depth;
  int x0, x1, y0, y1;  // inclusive pixel box of the pixel centres within the extent, clipped to the image
};

// The per-call geometry: projected Gaussians, colours and tile lists (all in the tape's arena). The forward builds
// it (projection, then binning); the backward context keeps it.
template <class T>
struct Frame {
  int D = 4, tiles_x = 0, tiles_y = 0;
  std::span<Proj<T>> proj;  // [N]
  std::span<T> colours;     // [N, 4] RGB and depth
  const T* feat = nullptr;  // [N, F] the feature channels (the input's values)
  int F = 0;
  std::span<std::int32_t> tile_off;   // [tiles + 1]
  std::span<std::int32_t> tile_list;  // [intersections] Gaussian ids, per tile front to back
  std::span<std::int32_t> vis;        // [visible] ids in depth order
  std::span<std::int32_t> g_off;      // [visible + 1] offsets into g_slots
  std::span<std::int32_t> g_slots;    // [intersections] positions in tile_list of each visible Gaussian
};

template <class U, class T>
std::span<U> arena_array(ad::Tape<T>& tape, Index n) {
  static_assert(alignof(U) <= 64);
  const Index elems = std::max<Index>(1, (n * Index(sizeof(U)) + Index(sizeof(T)) - 1) / Index(sizeof(T)));
  T* mem = tape.alloc(ad::Shape{elems}).data();
  return {reinterpret_cast<U*>(mem), std::size_t(n)};
}

}  // namespace mvhr::splat::detail
