// Stage 3's networks — the frozen stage-2 model, PersonPooling (pool_mlp) and SmplHead in one parameter store —
// and the forward pass from a scene's tokens to posed bodies. Internal to stage 3.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <optional>
#include <random>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "geom/rotation.h"
#include "smpl/lbs.h"
#include "smpl/regression.h"
#include "train/stage3_scene.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

// The networks: the frozen stage-2 model, pool_mlp and the SMPL head in one store, and the per-scene camera
// corrections ("camera_refine.<scene>", [V − 1, 6]: views 2..V; the first view is the frame).
struct Stage3Model {
  Stage2Model base;
  smpl::PersonPooling<float> pool;
  smpl::SmplHead<float> head;
  Stage3Model(const Stage3Options& o, Index F, Index G) : base(o.model, F, G, std::uint64_t(o.train.seed)) {
    const std::uint64_t seed = std::uint64_t(o.train.seed);
    pool = smpl::PersonPooling<float>(base.store, "pool_mlp", o.model.pooling.sampled_maps ? F + G : F, o.model.pooling,
                                      seed + 4);
    head = smpl::SmplHead<float>(base.store, "smpl_head", o.model.pooling.token_dim, o.model.smpl_head, seed + 5);
  }
  // The root rotation the pose head starts at (the other joints start at identity).
  void set_initial_root(const Eigen::Matrix3d& R) {
    ad::Parameter<float>& b = base.store.get("smpl_head.pose.bias");
    const geom::Vector6d x = geom::matrix_to_rot6d(R);
    for (int a = 0; a < 6; ++a) b.value[a] = float(x[a]);
  }
  // Sets the scale head's bias so the initial scale is s0.
  void set_initial_scale(double s0, double eps) {
    ad::Parameter<float>& b = base.store.get("smpl_head.scale.bias");
    const double x = std::max(1e-6, s0 - eps);
    b.value.fill(float(x > 20 ? x : std::log(std::expm1(x))));
  }
};

struct Persons {
  std::vector<int> ids;  // label of each predicted person (3D label id or cluster id)
  smpl::SmplHeadOutputs<float> out;
  smpl::BodyOutputs<float> body;
  bool empty() const { return ids.empty(); }
};

Persons predict_persons(ad::Tapef& tape, const Stage3Model& m, const smpl::BodyModel<float>& body, const Stage3Scene& s,
                        const std::vector<std::int32_t>& labels, int P);

}  // namespace mvhr::train
