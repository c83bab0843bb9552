// SMPL body model files: the official layout converted to .npz (as the smplx package reads it), extra joint
// regressors (.npy), and the writer used for the generated test body.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "autodiff/tensor.h"

namespace mvhr::smpl {

inline constexpr int kNumJoints = 24;
inline constexpr int kNumPoseBasis = 9 * (kNumJoints - 1);  // 207: (R_j − I) for j = 1..23, row-major 3×3

// A model in double, C order, exactly the official arrays (V vertices, B shape directions, F faces).
struct SmplModelData {
  ad::Tensord v_template;                 // [V, 3]
  ad::Tensord shapedirs;                  // [V, 3, B]
  ad::Tensord posedirs;                   // [V, 3, 207]
  ad::Tensord j_regressor;                // [24, V] (dense)
  ad::Tensord weights;                    // [V, 24]
  std::array<int, kNumJoints> parents{};  // kintree_table[0]; the root is −1
  std::vector<std::int32_t> faces;        // [F, 3], 0-based vertex indices
  // Extra evaluation joint sets by name ("h36m17", "coco17"): regressors [J, V] applied to the final vertices.
  std::map<std::string, ad::Tensord> joint_regressors;

  int num_vertices() const { return int(v_template.shape().rank() ? v_template.shape()[0] : 0); }
  int num_betas() const { return int(shapedirs.shape().rank() == 3 ? shapedirs.shape()[2] : 0); }
  int num_faces() const { return int(faces.size() / 3); }
  // Throws std::invalid_argument naming the field when shapes, parents or face indices are inconsistent.
  void validate() const;
};

// Loads an official-layout .npz: keys v_template, shapedirs, posedirs, J_regressor, weights, kintree_table, f
// (other keys are ignored). Any stored dtype (float32/64, int32/64, uint32 ...), C or Fortran order, stored or
// deflated members. kintree_table's root parent may be −1 or 4294967295. Throws std::runtime_error naming the file
// and key for a missing key, a wrong shape, a non-numeric array (e.g. a pickled scipy.sparse J_regressor) or bad
// indices. `max_betas` ≥ 0 keeps only the first max_betas shape directions (error if the file has fewer).
SmplModelData load_smpl_model(const std::string& path, int max_betas = -1);

// A joint regressor .npy [J, V] for a model with V vertices; error naming the file otherwise.
ad::Tensord load_joint_regressor(const std::string& path, int num_vertices);

// Writes the official layout (float64 arrays, kintree_table int64 [2, 24] with root −1, f int32); extra joint
// regressors are not written. Atomic.
void write_smpl_model(const std::string& path, const SmplModelData& model, bool compress);

}  // namespace mvhr::smpl
