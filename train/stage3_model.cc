#include "train/stage3_model.h"

#include <omp.h>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>
#include <random>
#include <set>
#include <sstream>

#include <yaml-cpp/yaml.h>
#include <opencv2/imgproc.hpp>
#include <optional>
#include "autodiff/checkpoint.h"
#include "autodiff/ops.h"
#include "autodiff/optim.h"
#include "eval/alignment.h"
#include "eval/evaluate.h"
#include "geom/camera_io.h"
#include "geom/plane.h"
#include "geom/projection.h"
#include "geom/rotation.h"
#include "geom/triangulate.h"
#include "scene/exr.h"
#include "smpl/mesh_io.h"
#include "smpl/model_io.h"
#include "splat/ply.h"
#include "splat/rasterize.h"
#include "train/config.h"
#include "train/run_dir.h"
#include "train/stage2_model.h"
#include "train/trainer.h"
#include "util/atomic_file.h"
#include "util/log.h"
#include "util/memory.h"
#include "util/text.h"

#include "train/person_evidence.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

Persons predict_persons(ad::Tapef& tape, const Stage3Model& m, const smpl::BodyModel<float>& body, const Stage3Scene& s,
                        const std::vector<std::int32_t>& labels, int P) {
  Persons r;
  if (P == 0) return r;
  const bool centred = m.head.options().pelvis == smpl::PelvisSource::kMaps;
  std::vector<std::uint8_t> has_centre;
  std::optional<Varf> centres;
  if (centred) centres = tape.constant_copy(measured_centres(s, labels, P, m.pool.options().gamma, has_centre).ref());
  const smpl::PooledPersons<float> pooled =
      m.pool.forward(tape, tape.constant(s.ft), tape.constant(s.p), tape.constant(s.h), labels, P,
                     centres ? &*centres : nullptr, has_centre);
  const std::vector<std::int32_t> rows = pooled.valid_rows();
  if (rows.empty()) return r;
  for (std::int32_t q : rows) r.ids.push_back(q + 1);
  std::optional<Tensorf> frames;
  if (m.head.options().root != smpl::RootSource::kRegressed)
    frames = measured_roots(s, labels, rows, m.pool.options().gamma,
                            m.head.options().root == smpl::RootSource::kMapsUpright);
  r.out = m.head.forward(tape, ad::gather_rows(pooled.tokens, rows), ad::gather_rows(pooled.centroids, rows),
                         frames ? &*frames : nullptr);
  if (centred) {  // the pelvis, s·J_0(β) + transl, at the centre + offset: transl −= s·(j_0 + J_0,β β)
    const Index b = r.out.betas.shape()[1];
    Tensorf j0(ad::Shape{1, 3}), dirs(ad::Shape{b, 3});
    for (int a = 0; a < 3; ++a) {
      j0[a] = body.j_template[a];
      for (Index k = 0; k < b; ++k) dirs[k * 3 + a] = body.j_shapedirs[Index(a) * body.j_shapedirs.shape()[1] + k];
    }
    r.out.transl = r.out.transl - r.out.scale * (ad::matmul(r.out.betas, tape.constant_copy(dirs.ref())) +
                                                 tape.constant_copy(j0.ref()));
  }
  r.body = smpl::body_forward(body, r.out.body_inputs());
  return r;
}

}  // namespace mvhr::train
