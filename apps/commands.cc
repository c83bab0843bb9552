#include "apps/commands.h"

#include <array>

namespace mvhr::cli {

namespace {
// To add a subcommand: declare int cmd_<name>(std::span<const std::string>) in commands.h, implement it in
// apps/cmd_<name>.cc, and add one line here.
constexpr std::array kCommands = {
    CommandInfo{"fit", "foundation demo: fit a human-occupancy MLP (config, checkpoints, --resume)", &cmd_fit},
    CommandInfo{"config", "check a YAML config and print it fully resolved (defaults, overrides)", &cmd_config},
    CommandInfo{"train", "train a stage of the method from a YAML config (checkpoints, --resume, eval)", &cmd_train},
    CommandInfo{"synth", "generate a synthetic multi-view multi-person dataset (simulated backbone maps)", &cmd_synth},
    CommandInfo{"masks", "render instance masks of bundles from their ground-truth SMPL bodies", &cmd_masks},
    CommandInfo{"check", "validate scene bundles and write preview pictures", &cmd_check},
    CommandInfo{"infer", "feed-forward inference of a trained model on bundles (predictions, meshes, overlays)",
                &cmd_infer},
    CommandInfo{"view", "a self-contained HTML page of inference outputs in 3D (tokens, meshes, cameras, overlays)",
                &cmd_view},
    CommandInfo{"sweep", "ablation sweeps: variants × seeds, datasets and stages cached by config hash, a report",
                &cmd_sweep},
    CommandInfo{"report", "the paper's tables (Markdown + CSV) from run folders, mean ± std over seeds", &cmd_report},
    CommandInfo{"eval", "score predictions.json against ground-truth bundles (cameras, MPJPE, AIDP)", &cmd_eval},
    CommandInfo{"bench", "benchmark suites printed as JSON (autodiff, smpl, splat, stage1, pipeline, register)",
                &cmd_bench},
    CommandInfo{"smpl", "pose an SMPL-layout body model (JSON/OBJ/PLY out); write the generated test body", &cmd_smpl},
    CommandInfo{"render", "render a 3DGS .ply from a camera of a cameras.json to EXR/PNG", &cmd_render},
    CommandInfo{"ckpt", "checkpoint tools: export parameters as .npz, list tensors", &cmd_ckpt},
};
}  // namespace

std::span<const CommandInfo> commands() { return kCommands; }

const CommandInfo* find_command(std::string_view name) {
  for (const CommandInfo& c : kCommands) {
    if (c.name == name) return &c;
  }
  return nullptr;
}

}  // namespace mvhr::cli
