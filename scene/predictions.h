// predictions.json: one scene's predicted cameras, persons (SMPL parameters and joints) and per-view identities or
// instance maps — the typed record with its reader and writer side by side (the method writes it, `mvhr eval`
// reads it). The layout is in docs/formats.md.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "geom/camera.h"

namespace mvhr::scene {

// A person's SMPL parameters with a global scale (posed = scale·(body without translation) + transl).
struct PredictedSmpl {
  std::vector<double> global_orient;  // [3] axis-angle
  std::vector<double> body_pose;      // [69] axis-angle, 23 joints
  std::vector<double> betas;          // [B]
  std::vector<double> transl;         // [3]
  double scale = 1;
};

struct PredictedPerson {
  int id = 0;
  std::optional<PredictedSmpl> smpl;  // absent: joints only (e.g. a per-view ablation or a triangulation)
  Eigen::MatrixX3d joints3d;          // [J, 3] in the predicted cameras' frame
};

// view → ground-truth person id → predicted id (−1: not found).
using ViewIdentities = std::map<std::string, std::map<int, int>>;

struct Predictions {
  std::string path;  // the file it was read from (empty for one made in memory)
  std::string scene, joint_set = "smpl24";
  std::vector<geom::Camera> cameras;
  std::optional<std::vector<PredictedPerson>> persons;  // absent: a stage that does not regress bodies
  std::optional<ViewIdentities> view_identities;
  // view → the 16-bit instance map of predicted ids: read_predictions resolves the paths against the file's folder;
  // write_predictions writes them as given (relative to the file).
  std::map<std::string, std::string> view_instances;
};

// Throws std::runtime_error naming the file and the field on any problem.
Predictions read_predictions(const std::string& path);
// Writes `p` to `path` atomically (JSON, one space of indent). Round trip: read_predictions(path) gives `p` back
// with the view_instances resolved.
void write_predictions(const std::string& path, const Predictions& p);
// A predictions.json, or a folder searched recursively for predictions.json files (sorted).
std::vector<std::string> find_predictions(const std::string& path);

}  // namespace mvhr::scene
