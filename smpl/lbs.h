// Differentiable SMPL linear blend skinning (exactly the smplx package's lbs), batched over P persons.
//
//   v_shaped = v_template + shapedirs·β;  J = J_regressor·v_shaped (= J_regressor·v_template +
//   (J_regressor·shapedirs)·β) R_j = Rodrigues(r_j) with θ = ‖r_j + 1e-8‖ (axis-angle) or Gram–Schmidt (6D);
//   pose_feature = (R_1..23 − I) v_posed = v_shaped + posedirs·pose_feature;  G_j = G_parent·[R_j | J_j − J_parent];
//   A_j = [R^G_j | t^G_j − R^G_j J_j] vertices = s·Σ_j w_vj A_j·[v_posed; 1] + t;  joints = s·t^G + t;  extra joint
//   sets = regressor · vertices.
// Layout: per-person rows; vertices [P, V*3] (row p: x0 y0 z0 x1 ...), joints [P, 72], rotations [P*24, 9].
// The model arrays enter the ops as tape constants (no gradient; an op throws if one requires a gradient).
#pragma once

#include <array>
#include <map>
#include <string>
#include <vector>

#include "autodiff/tape.h"
#include "smpl/model_io.h"

namespace mvhr::smpl {

// The model's arrays in T, laid out for the ops below. Build once; must outlive every tape step that uses it.
template <class T>
struct BodyModel {
  explicit BodyModel(const SmplModelData& data);  // validates; needs B ≥ 1 shape directions
  int num_vertices = 0, num_betas = 0;
  ad::Tensor<T> v_template;   // [1, V*3]
  ad::Tensor<T> blend_dirs;   // [V*3, B + 207]: row (v, k) = shapedirs[v, k, :] then posedirs[v, k, :]
  ad::Tensor<T> j_template;   // [1, 72]  J_regressor · v_template
  ad::Tensor<T> j_shapedirs;  // [72, B]  J_regressor · shapedirs
  ad::Tensor<T> weights;      // [V, 24]
  std::array<int, kNumJoints> parents{};
  std::vector<std::int32_t> faces;                        // [F, 3]
  std::map<std::string, ad::Tensor<T>> joint_regressors;  // name → [J, V]
};

// ---- ops ----------------------------------------------------------------------------------------------------
// Rest-pose joints of the shaped body: betas [P, b] (1 ≤ b ≤ B; missing betas are 0), j_template [1, 72],
// j_shapedirs [72, B] → J [P*24, 3], J_p = j_template + j_shapedirs[:, :b]·β_p.
// d: dL/dβ_p = j_shapedirs[:, :b]ᵀ · dL/dJ_p.
template <class T>
ad::Var<T> shaped_joints(const ad::Var<T>& betas, const ad::Var<T>& j_template, const ad::Var<T>& j_shapedirs);

// Shape blend shapes + pose correctives as one product over persons: betas [P, b], R [P*24, 9], v_template
// [1, V*3], blend_dirs [V*3, B + 207] → v_posed [P, V*3] = v_template + C·blend_dirsᵀ, with the coefficients
// C_p = [β_p, 0 (B − b), vec(R_p,1 − I), ..., vec(R_p,23 − I)] [P, B + 207]. blend_dirs is streamed once per
// pass for all persons (forward rows split over threads; backward in fixed row blocks, deterministic).
// d: dL/dC = dL/dv_posed · blend_dirs; dL/dβ = dL/dC[:, :b]; dL/dR_pj = dL/dC[p, B + 9(j−1) ...] (j ≥ 1; the root
// rotation gets none).
template <class T>
ad::Var<T> blend_vertices(const ad::Var<T>& betas, const ad::Var<T>& R, const ad::Var<T>& v_template,
                          const ad::Var<T>& blend_dirs);

// Fused skinning: v_posed [P, V*3], A [P*24, 12] (row-major 3×4), weights [V, 24] → [P, V*3],
// out_pv = T_pv·[v_posed_pv; 1] with T_pv = Σ_j w_vj A_pj (zero weights skipped; T kept for backward).
// d: dL/dv_posed_pv = T_pv,Rᵀ g_pv;  dL/dT_pv = g_pv [v_posed_pv; 1]ᵀ;  dL/dA_pj = Σ_v w_vj dL/dT_pv (fixed vertex
// blocks, partials added in order: deterministic for any thread count).
template <class T>
ad::Var<T> skin_vertices(const ad::Var<T>& v_posed, const ad::Var<T>& A, const ad::Var<T>& weights);

// x [P, M*3], optional scale [P, 1] (an empty Var means 1), transl [P, 3] → s_p·x_pm + t_p.
// d: dL/dx = s·g;  dL/ds_p = Σ_m g_pm·x_pm;  dL/dt_p = Σ_m g_pm.
template <class T>
ad::Var<T> scale_translate(const ad::Var<T>& x, const ad::Var<T>& scale, const ad::Var<T>& transl);

// Joint regression on posed vertices: verts [P, V*3], regressor [J, V] → [P, J*3], out_p = regressor · verts_p.
// d: dL/dverts_p = regressorᵀ · dL/dout_p.
template <class T>
ad::Var<T> regress_joints(const ad::Var<T>& verts, const ad::Var<T>& regressor);

// ---- the body model -----------------------------------------------------------------------------------------
template <class T>
struct BodyInputs {
  ad::Var<T> pose;  // [P, 72] axis-angle (global_orient then body_pose) or [P, 144] 6D (24 × [R00 R10 R20 R01 R11 R21])
  ad::Var<T> betas;   // [P, b], 1 ≤ b ≤ B; empty = zeros
  ad::Var<T> transl;  // [P, 3]; empty = zeros
  ad::Var<T> scale;   // [P, 1]; empty = 1
};

template <class T>
struct BodyOutputs {
  ad::Var<T> vertices;                           // [P, V*3]
  ad::Var<T> joints;                             // [P, 72] the chain's translations (smpl24)
  ad::Var<T> rotations;                          // [P*24, 9] local rotations
  std::map<std::string, ad::Var<T>> joint_sets;  // name → [P, J*3], regressed on `vertices`
};

// The whole model on the inputs' tape. Throws std::invalid_argument naming the input for bad shapes.
template <class T>
BodyOutputs<T> body_forward(const BodyModel<T>& model, const BodyInputs<T>& in);

// ---- plain double convenience (the command line, tests) ----------------------------------------------------
struct SmplParams {
  std::vector<double> pose;   // 72 (axis-angle) or 144 (6D)
  std::vector<double> betas;  // ≤ B (may be empty)
  std::array<double, 3> transl{};
  double scale = 1;
};
struct PosedBody {
  ad::Tensord vertices;                           // [V, 3]
  ad::Tensord joints;                             // [24, 3]
  std::map<std::string, ad::Tensord> joint_sets;  // [J, 3]
};
PosedBody pose_body(const BodyModel<double>& model, const SmplParams& params);

}  // namespace mvhr::smpl
