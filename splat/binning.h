// Internal to splat/ (not public API): tile binning of the projected Gaussians.
//
// The visible Gaussians in (depth, index) order and, per 16 × 16 tile, the list of those whose pixel box touches it,
// front to back; and where each tile's blending stops when only some Gaussians are active.
#pragma once

#include <cstdint>
#include <span>

#include "splat/frame.h"

namespace mvhr::splat::detail {

// Bins the projected Gaussians f.proj into f.tiles_x × f.tiles_y tiles: fills f.vis, f.g_off, f.g_slots,
// f.tile_off and f.tile_list (in the tape's arena) and the visible/intersection counts of stats. The lists are
// those of one serial pass, on any number of threads. Throws std::invalid_argument past 2^31 intersections.
template <class T>
void bin_gaussians(ad::Tape<T>& tape, Frame<T>& f, RasterizeStats* stats);

// [tiles]: per tile, where its blending stops in f.tile_list (active [N]): the tile's start for a tile whose list
// holds no Gaussian with active[i] != 0; else its end, or with `after_last` one past its last active entry.
template <class T>
std::span<std::int32_t> active_tile_ends(ad::Tape<T>& tape, const Frame<T>& f, std::span<const std::uint8_t> active,
                                         bool after_last);

}  // namespace mvhr::splat::detail
