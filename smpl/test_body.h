// The generated SMPL-compatible test body. NOT SMPL: a procedural stand-in with SMPL's 24-joint tree, joint
// order and file layout, for machines without the licensed model files.
#pragma once

#include <cstdint>

#include "smpl/model_io.h"

namespace mvhr::smpl {

// The body: one closed capsule mesh (rings around the axis, two poles) per bone of the SMPL tree (parent →
// child, T-pose, y up, metres, joints placed by hand near SMPL's), plus end blobs for the head, hands and
// feet — 28 closed components, 3416 vertices, 6720 faces, outward-facing triangles. Skinning weights fall off
// with the distance to the bones (each bone is moved by its parent joint), J_regressor averages the ring of
// vertices centred on each joint (so J_regressor · v_template is the joint exactly), 10 shape directions
// (height, girth, leg length, arm length, shoulder width, torso length, belly, hip width, head size, limb girth)
// and small pose correctives (a bulge around a bent joint). Deterministic.
SmplModelData make_test_body();

}  // namespace mvhr::smpl

namespace mvhr::smpl {

// Random SMPL-shaped arrays (not a body): V vertices, B shape directions, posedirs dense N(0, 0.01²),
// J_regressor and weights rows non-negative summing to 1, F = 2V random faces. For benchmarks and tests.
SmplModelData make_random_model(int num_vertices, int num_betas, std::uint64_t seed);

}  // namespace mvhr::smpl
