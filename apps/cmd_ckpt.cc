// mvhr ckpt: inspect checkpoints and export their parameters as a numpy archive.
#include <iostream>

#include "apps/args.h"
#include "apps/commands.h"
#include "autodiff/checkpoint.h"
#include "train/config.h"
#include "train/model_spec.h"
#include "util/npz.h"

namespace mvhr::cli {

namespace {

int ckpt_export(std::span<const std::string> args) {
  ArgParser p("mvhr ckpt export",
              "Writes every parameter of a checkpoint to a .npz archive (one array per parameter, named as in\n"
              "mvhr, e.g. 'gaussian_head.layers.0.weight', dtype as stored), readable with numpy.load.");
  p.positional("checkpoint", "checkpoint file (.ckpt)")
      .positional("out", "output .npz")
      .flag("compress", "deflate the members (like np.savez_compressed)")
      .flag("with-optimizer", "also export optimiser state as '<param>/<state>' arrays");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  const std::string& in = a.positional()[0];
  const std::string& out = a.positional()[1];
  const ad::Checkpoint c = ad::Checkpoint::load(in);
  NpzArrays arrays;
  for (const auto& [name, t] : c.tensors()) {
    std::string key;
    if (name.rfind("param/", 0) == 0)
      key = name.substr(6);
    else if (name.rfind("optim/", 0) == 0 && a.flag("with-optimizer"))
      key = name;
    else
      continue;
    NpyArray arr;
    arr.dtype_descr = t.dtype == ad::DType::kFloat32 ? "<f4" : "<f8";
    arr.shape.assign(t.shape.dims().begin(), t.shape.dims().end());
    arr.data = t.data;
    arrays[key] = std::move(arr);
  }
  if (arrays.empty()) throw std::runtime_error(in + ": checkpoint holds no parameters");
  write_npz(out, arrays, a.flag("compress"));
  std::cout << "wrote " << arrays.size() << " arrays to " << out << "\n";
  return 0;
}

int ckpt_info(std::span<const std::string> args) {
  ArgParser p("mvhr ckpt info", "Lists a checkpoint's tensors (name, dtype, shape) and its trainer metadata.");
  p.positional("checkpoint", "checkpoint file (.ckpt)");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  const ad::Checkpoint c = ad::Checkpoint::load(a.positional()[0]);
  for (const auto& [name, t] : c.tensors())
    std::cout << name << "  " << to_string(t.dtype) << " " << t.shape.str() << "\n";
  std::cout << "meta: " << c.meta.dump(1) << "\n";
  return 0;
}

int ckpt_upgrade(std::span<const std::string> args) {
  ArgParser p("mvhr ckpt upgrade",
              "Gives a checkpoint written before model specs its spec (the networks and the choices that define\n"
              "them, which later stages and inference build the model from), taken from the config it was trained\n"
              "with: its run folder's config.yaml, in the older layout where a stage's config repeated the earlier\n"
              "stages' model sections. The parameters are copied unchanged; the result is written atomically.");
  p.positional("checkpoint", "checkpoint file (.ckpt) without a model spec")
      .option("config", "FILE", "the config.yaml of the run that wrote it")
      .option("out", "FILE", "the upgraded checkpoint");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  const std::string& in = a.positional()[0];
  const auto config = a.get_optional("config");
  const auto out = a.get_optional("out");
  if (!config || !out) throw UsageError("mvhr ckpt upgrade needs --config and --out");
  ad::Checkpoint c = ad::Checkpoint::load(in);
  if (c.meta.contains("model_spec"))
    throw std::runtime_error(in + ": already has a model spec (\"model_spec\" in its metadata); nothing to upgrade");
  const train::ModelSpec spec = train::legacy_model_spec(load_config_file(*config));
  for (int k = 1; k <= spec.stages; ++k)
    for (const std::string& prefix : train::model_part_prefixes(spec, k)) {
      bool found = false;
      for (const auto& [name, t] : c.tensors()) found = found || name.rfind("param/" + prefix, 0) == 0;
      if (!found)
        throw std::runtime_error(in + ": no '" + prefix + "*' parameters, which the model sections of " + *config +
                                 " (stage " + std::to_string(spec.stages) + ") say it has");
    }
  c.meta.erase("model");
  c.meta["model_spec"] = train::model_spec_json(spec);
  c.save(*out);
  std::cout << "wrote " << *out << " (model spec of stages 1.." << spec.stages << " from " << *config << ")\n";
  return 0;
}

}  // namespace

int cmd_ckpt(std::span<const std::string> args) {
  if (args.empty() || args[0] == "--help" || args[0] == "-h") {
    std::cout << "usage: mvhr ckpt ACTION ...\n\nactions:\n  export CKPT OUT.npz  parameters as a numpy archive\n"
                 "  info CKPT            tensors and metadata\n"
                 "  upgrade CKPT --config RUN/config.yaml --out NEW.ckpt  add the model spec to an older checkpoint\n";
    return args.empty() ? 2 : 0;
  }
  if (args[0] == "export") return ckpt_export(args.subspan(1));
  if (args[0] == "info") return ckpt_info(args.subspan(1));
  if (args[0] == "upgrade") return ckpt_upgrade(args.subspan(1));
  throw UsageError("unknown action '" + args[0] + "'; known: export, info, upgrade");
}

}  // namespace mvhr::cli
