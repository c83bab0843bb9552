#include "apps/schemas.h"

#include <array>

#include "train/fit_demo.h"
#include "train/options.h"
#include "train/stage1.h"
#include "train/stage2.h"
#include "train/stage3.h"

namespace mvhr::cli {

std::string resolve_synth_schema(const ConfigTree& tree, bool with_help);  // apps/cmd_synth.cc

namespace {
// To add a schema: include its header and add one line {name, summary, &resolve_as<YourOptions>}.
constexpr std::array kSchemas = {
    SchemaInfo{"train", "TrainOptions: optimiser, learning-rate schedule, checkpoints (train/options.h)",
               &resolve_as<TrainOptions>, &defaults_of<TrainOptions>},
    SchemaInfo{"fit", "FitOptions: the foundation demo, mvhr fit (train/fit_demo.h)", &resolve_as<train::FitOptions>,
               &defaults_of<train::FitOptions>},
    SchemaInfo{"stage1", "Stage1Options: fusion, GaussianHead, stage-1 losses, mvhr train (train/stage1.h)",
               &resolve_as<train::Stage1Options>, &defaults_of<train::Stage1Options>},
    SchemaInfo{"stage2",
               "Stage2Options: sampling, fuse_mlp, embeddings, contrastive losses, clustering (train/stage2.h)",
               &resolve_as<train::Stage2Options>, &defaults_of<train::Stage2Options>},
    SchemaInfo{"stage3", "Stage3Options: person pooling, SMPL head, stage-3 losses, camera refinement (train/stage3.h)",
               &resolve_as<train::Stage3Options>, &defaults_of<train::Stage3Options>},
    SchemaInfo{"synth", "SynthOptions under synth: the synthetic dataset, mvhr synth (scene/synth.h)",
               &resolve_synth_schema},
};
}  // namespace

std::span<const SchemaInfo> schemas() { return kSchemas; }

const SchemaInfo* find_schema(std::string_view name) {
  for (const SchemaInfo& s : kSchemas) {
    if (s.name == name) return &s;
  }
  return nullptr;
}

std::string schema_names() {
  std::string s;
  for (const SchemaInfo& info : kSchemas) s += (s.empty() ? "" : ", ") + std::string(info.name);
  return s;
}

}  // namespace mvhr::cli
