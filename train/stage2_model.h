// The stage-2 model as later stages use it: a scene's fixed inputs (tokens, map samples, 3D labels), the networks
// (g_θ, fuse_mlp, embed_mlp, the projection head), the forward pass and the instances (clusters, instance maps).
#pragma once

#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "autodiff/nn.h"
#include "fusion/cross_modal.h"
#include "fusion/gaussian_head.h"
#include "fusion/reproject.h"
#include "scene/masks.h"
#include "smpl/lbs.h"
#include "splat/rasterize.h"
#include "train/stage1.h"
#include "train/stage2.h"

namespace mvhr::train {

// A scene with everything stage 2 needs that does not change during training.
struct Stage2Scene {
  Stage1Scene s1;
  fusion::Samples samples;             // every visible (token, view) pair, all tokens
  std::vector<std::int32_t> labels3d;  // per token: majority instance id over its visible projections (0 none)
  std::vector<std::vector<std::int32_t>> instance_pixels;  // per view: pixels with an instance id > 0
  std::vector<std::int32_t> person3d;  // per token: ground-truth person within eval.distance (when a model is given)
};

// The pixels of a view with an instance id > 0 (row-major indices i·W + j).
std::vector<std::int32_t> instance_pixels_of(const ViewData& v);

// Loads a bundle and samples the maps as `spec` says (its fusion and sampling parts); `model` (optional) gives
// person3d from the ground-truth bodies, within person_distance of a body.
Stage2Scene make_stage2_scene(const ModelSpec& spec, const DataOptions& data, const std::string& dir,
                              const smpl::BodyModel<double>* model, double person_distance = 0);
Stage2Scene make_stage2_scene(const ModelSpec& spec, SceneSample sample, const smpl::BodyModel<double>* model,
                              double person_distance = 0);
std::vector<Stage2Scene> load_stage2_scenes(const ModelSpec& spec, const DataOptions& data, const std::string& split,
                                            int max, const smpl::BodyModel<double>* model, double person_distance = 0);
// The same for the named scenes of data.dir.
std::vector<Stage2Scene> load_stage2_names(const ModelSpec& spec, const DataOptions& data,
                                           const std::vector<std::string>& names,
                                           const smpl::BodyModel<double>* model = nullptr, double person_distance = 0);

// The "w/o SCL" baseline as token labels: each view's instance ids shuffled independently (seeded; what a
// per-image instance segmenter gives), lifted onto the human tokens at their visible projections, views linked by
// the tokens they share; a token's label is the majority of its linked ids (1..P, 0 none). No embeddings.
std::vector<std::int32_t> no_scl_token_labels(const Stage2Scene& c, std::uint64_t seed);

// The networks of stage 2 ("gaussian_head.", "fuse_mlp.", "embed_mlp.", "proj_mlp." in one store), built from parts
// 1 and 2 of a model spec.
struct Stage2Model {
  ModelSpec spec;
  ad::ParameterStore<float> store;
  fusion::GaussianHead<float> head;
  fusion::CrossModalFusion<float> fuse;
  ad::Mlp<float> embed, proj;
  // F: token feature width, G: width of a sampled map vector; seed: the initialisation's.
  Stage2Model(const ModelSpec& spec, ad::Index F, ad::Index G, std::uint64_t seed);
};

struct Stage2Forward {
  fusion::GaussianParams<float> g;    // decoded from the enhanced features
  ad::Varf ft;                        // [T, F] enhanced features f̃
  ad::Varf e;                         // [T, D] unit embeddings
  std::vector<std::int32_t> human;    // human tokens (h > τ_h under the pre-fusion head)
  std::vector<std::int32_t> samples;  // indices into Stage2Scene::samples of human tokens
};
Stage2Forward stage2_forward(ad::Tapef& tape, const Stage2Model& m, const Stage2Scene& c);

// One scene's stage-2 loss on a fresh tape (the ramp of the contrastive weights in [0, 1]; `rng` samples the
// instance pixels): forward, and backward into the parameters when `backward`. The terms by name ("loss": the total).
std::map<std::string, double> stage2_step(ad::Tapef& tape, const Stage2Model& m, const Stage2Scene& scene,
                                          const Stage2Options& o, double ramp, std::mt19937_64& rng, bool backward);

struct SceneInstances {
  std::vector<std::int32_t> labels;           // per token, 0..P (clusters of the human tokens' embeddings)
  std::vector<scene::InstanceMap> view_maps;  // predicted instance maps, one per view
  splat::RasterizeStats map_stats;            // the instance maps' renders, summed over the views (not cached)
};
// Clusters the human tokens' embeddings and renders the per-view instance maps (no gradient; resets the tape).
// forward_out (optional) receives the forward pass, valid until the tape is next reset. `given` (optional, one
// label per token): these labels instead of the clusters, rendered as they are (no clustering is run).
SceneInstances scene_instances(ad::Tapef& tape, const Stage2Model& m, const Stage2Scene& c, const InstanceOptions& o,
                               Stage2Forward* forward_out = nullptr, const std::vector<std::int32_t>* given = nullptr);

// Renders the one-hot of token labels (0 = none) with the colour pass's weights; per pixel the arg-max where the
// rendered human mask exceeds io.threshold (io.source "rendered"), or each region of the view's 2D instance mask
// labelled by label_mask_regions (io.source "masks"), the weights rendered at io.render_scale of the image size and
// read bilinearly. `prune` renders only the tiles that can change the maps (the same maps, less work): the tiles
// labelled Gaussians touch ("masks"), the tiles human Gaussians touch ("rendered" at render_scale 1). stats
// (optional) receives the renders' counts summed over the views (Gaussians projected, tile and pixel pairs).
std::vector<scene::InstanceMap> render_instance_maps(const fusion::GaussianParams<float>& g,
                                                     const std::vector<std::int32_t>& labels,
                                                     const std::vector<ViewData>& views,
                                                     const InstanceMapOptions& io = {}, bool prune = true,
                                                     splat::RasterizeStats* stats = nullptr);

// Optional depth check of label_mask_regions: a region's depth (e.g. the median backbone depth over it) against
// each label's (e.g. the median camera depth of its Gaussians) multiplies the overlap by exp(−½ (Δz / (tol·z))²).
struct MaskDepths {
  std::map<int, double> region;  // region id → depth (missing or NaN: no check for that region)
  std::vector<double> label;     // [P] label k + 1's depth (NaN: no check)
  double tolerance = 0;          // relative; 0 = no check
};
// instance_maps.source "masks" for one view: each region (id > 0) of `regions` takes the label k (1..P) whose
// weight map weights[k − 1] (same size) overlaps it best by the soft IoU Σ_region w / (area + Σ_all w − Σ_region w)
// (times the depth factor), one region per label (Hungarian), when that overlap is > 0 and ≥ min_iou; other
// pixels are 0. Region ids are arbitrary: only which pixels share one is used.
scene::InstanceMap label_mask_regions(const scene::InstanceMap& regions,
                                      const std::vector<fusion::RowMatrixXf>& weights, double min_iou,
                                      const MaskDepths& depths = {});

}  // namespace mvhr::train
