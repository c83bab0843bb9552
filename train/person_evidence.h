// The person evidence stage 3 reads from a single-view regressor's maps: each person's measured root orientation
// (orient.NNN), its body centre triangulated from the centre maps (centre.NNN), and the scene's up direction from the
// ground plane of the tokens that are not human (to stand the measured roots upright).
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <random>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "train/stage3_scene.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

// smpl_head.root maps_upright: the scene's up direction in the estimated frame, the unit normal of the ground plane
// fitted to the tokens with h < 1/2 (RANSAC over fixed-seed triples, inliers within 0.01 frame units ≈ 5 cm at the
// default viewing distances, then least squares on the inliers), turned towards the cameras' centres. nullopt when
// fewer than 20 tokens qualify or the best plane holds fewer than a fifth of them.
std::optional<Eigen::Vector3d> ground_up(const Stage3Scene& s);

// The smallest rotation taking R's column 1 (the body's up) to `up` (unit), applied on the left.
Eigen::Matrix3d upright(const Eigen::Matrix3d& R, const Eigen::Vector3d& up);

// smpl_head.root maps: each listed person's measured orientation, the chordal mean of its tokens' orientations
// weighted as the pooling weights them (w = h^γ), [rows, 9] row-major; the identity for a person none of whose
// tokens has a measurement.
Tensorf measured_roots(const Stage3Scene& s, const std::vector<std::int32_t>& labels,
                       const std::vector<std::int32_t>& rows, double gamma, bool stand_upright);

// smpl_head.pelvis maps: persons 1..P's body centres, rows p − 1 of [P, 3], triangulated (DLT over the estimated
// cameras) from one 2D centre per view: the h^γ-weighted median, per image axis, of the centres read at the
// person's tokens' samples in that view (tokens at a person's edge may read a neighbour's value; the median keeps
// the majority). has[p − 1] = 0 (the row 0) for a person with a centre in fewer than two views or whose DLT fails.
Tensorf measured_centres(const Stage3Scene& s, const std::vector<std::int32_t>& labels, int P, double gamma,
                         std::vector<std::uint8_t>& has);

}  // namespace mvhr::train
