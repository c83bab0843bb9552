// mvhr eval: score predictions.json files against ground-truth scene bundles.
#include <iostream>

#include "apps/args.h"
#include "apps/commands.h"
#include "eval/evaluate.h"
#include "train/run_dir.h"
#include "util/atomic_file.h"
#include "util/mpi.h"

namespace mvhr::cli {

int cmd_eval(std::span<const std::string> args) {
  ArgParser p("mvhr eval",
              "Scores predictions against ground truth: camera AE, RRA@10, s-TE, s-CCA@10, AUC@10 after one Sim(3)\n"
              "alignment per scene (--camera-alignment); Hungarian person matching and CA-/GA-/PA-MPJPE; AIDP and id "
              "coverage from\n"
              "view_identities or view_instances. Needs only scene.json, gt/cameras.json, gt/persons.json (and\n"
              "views/<v>/instances.png for view_instances) of each bundle.");
  p.required_option("pred", "P", "a predictions.json, or a folder searched for predictions.json files")
      .required_option("gt", "G", "a scene bundle, or a dataset folder of bundles")
      .option("out", "FILE", "metrics.json to write (atomic); printed to stdout as well")
      .option("camera-alignment", "P",
              "centres (default: the Umeyama similarity of the camera centres, the published protocol of s-TE and "
              "s-CCA@10) | joint (centres and rotations fitted together)")
      .option("match-gate", "M", "metres: a prediction further than this from a person is no match (default 1)");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  eval::ScoreOptions score;
  if (auto c = a.get_optional("camera-alignment"))
    if (!from_string(*c, score.camera_alignment))
      throw UsageError("--camera-alignment: expected centres or joint, got '" + *c + "'");
  if (a.get_optional("match-gate")) {
    score.match_gate = a.get_double("match-gate");
    if (!(score.match_gate > 0)) throw UsageError("--match-gate: expected a positive number of metres");
  }
  // Under mpirun every rank scores its share of the scenes; rank 0 writes and prints the whole.
  nlohmann::json m = eval::evaluate(a.get("pred"), a.get("gt"), score, true);
  m["provenance"]["git_revision"] = train::git_revision();
  if (!mpi::is_root()) return 0;
  const std::string text = m.dump(1);
  if (auto out = a.get_optional("out")) write_file_atomic(*out, text + "\n");
  std::cout << text << std::endl;
  return 0;
}

}  // namespace mvhr::cli
