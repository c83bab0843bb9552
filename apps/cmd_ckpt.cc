// mvhr ckpt: inspect checkpoints and export their parameters as a numpy archive.
#include <iostream>

#include "apps/args.h"
#include "apps/commands.h"
#include "autodiff/checkpoint.h"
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

}  // namespace

int cmd_ckpt(std::span<const std::string> args) {
  if (args.empty() || args[0] == "--help" || args[0] == "-h") {
    std::cout << "usage: mvhr ckpt ACTION ...\n\nactions:\n  export CKPT OUT.npz  parameters as a numpy archive\n"
                 "  info CKPT            tensors and metadata\n";
    return args.empty() ? 2 : 0;
  }
  if (args[0] == "export") return ckpt_export(args.subspan(1));
  if (args[0] == "info") return ckpt_info(args.subspan(1));
  throw UsageError("unknown action '" + args[0] + "'; known: export, info");
}

}  // namespace mvhr::cli
