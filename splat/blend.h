// Internal to splat/ (not public API): per-tile alpha blending of the binned Gaussians and its VJP.
//
// Per 16 × 16 tile with SIMD over tile rows (splat/blend_forward.cc, splat/blend_backward.cc). The backward writes
// per-intersection gradient slots that the projection VJP sums.
//
// Forward per pixel, front to back: α = min(0.99, o·exp(−σ)), skip σ < 0 or α < 1/255, stop before the splat whose
// 1 − α would take T to ≤ 1e-4. Backward per pixel, back to front with T_i = T_{i+1}/(1 − α_i) from the saved
// T_final: dL/dc_i = α_i T_i · G, dL/dα_i = Σ_c G_c (c_i T_i − S_c/(1 − α_i)) + (G_alpha − G·bg)·T_final/(1 − α_i),
// S_c = Σ_{j>i} c_j α_j T_j; dα/do = exp(−σ), dα/dσ = −α where unclamped, 0 where the 0.99 clamp is active.
#pragma once

#include <cstdint>
#include <span>

#include "splat/frame.h"

namespace mvhr::splat::detail {

// Renders every tile of f into out [H, W, D + 1] (RenderLayout; bg [3] added as T_final·bg), T_final [H·W] and
// last [H·W] (the last contributor's list position + 1). tile_end [tiles] or empty (every list to its end): where
// each tile's blending stops in f.tile_list (active_tile_ends); a tile that blends nothing is left as an empty
// image. Returns the number of blended (Gaussian, pixel) pairs.
template <class T>
std::int64_t blend_forward(ad::Tape<T>& tape, const Frame<T>& f, const CamParams& cam,
                           std::span<const std::int32_t> tile_end, const T bg[3], T* out, T* T_final,
                           std::int32_t* last);

// VJP: from dL_dout [H, W, D + 1] and the forward's T_final, last, returns the slots [intersections, kSlotGeom + D]
// (in the tape's arena): per entry of f.tile_list, dL/d(mean2d, conic a b c, opacity, the D channels). detach: the
// channel entries only (the geometric ones are left 0).
template <class T>
std::span<T> blend_backward(ad::Tape<T>& tape, const Frame<T>& f, const CamParams& cam, const T bg[3], bool detach,
                            const T* dL_dout, const T* T_final, const std::int32_t* last);

}  // namespace mvhr::splat::detail
