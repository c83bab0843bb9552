// Stage 3's inference: test-time camera refinement, the persons as predictions (SMPL parameters, joints, meshes),
// the person fit to the views' detections, one scene through the feed-forward pipeline and its writers
// (predictions.json, instance maps, OBJ, PLY, overlays, timing.json). Internal to stage 3; `Pipeline` and
// `run_inference` (train/stage3.h) are its public face.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <map>
#include <optional>
#include <random>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "scene/predictions.h"
#include "smpl/model_io.h"
#include "smpl/person_fit.h"
#include "train/stage3_model.h"

namespace mvhr::train {

using ad::Index;
using ad::Tensorf;
using ad::Varf;

// Test-time refinement of views 2..V from the photometric term only (reads nothing under gt/).
std::vector<geom::Camera> refine_cameras(const Stage3Scene& s, const Stage3Options& o);

scene::PredictedSmpl predicted_smpl(const Persons& pr, Index q);

void write_predictions(const std::string& dir, const Stage3Scene& s, std::span<const geom::Camera> cams,
                       std::vector<scene::PredictedPerson> persons, bool with_instances);

// A predicted person in plain values (the tape is reset between scenes).
struct PersonOut {
  int id = 0;
  scene::PredictedSmpl smpl;
  Eigen::MatrixX3d joints, vertices;  // estimated frame
};

std::vector<PersonOut> persons_out(const Persons& pr, Index num_vertices);

std::vector<scene::PredictedPerson> predicted_persons(const std::vector<PersonOut>& ps);

// person_fit: the views' detections a person is fitted to. In each view, the person's region is where the
// instance map `maps[v]` holds its label (the predicted maps of the clusters), and its detection the one of the
// instances.png region covering most of it; with maps = nullptr (the association oracle, persons by the 3D labels),
// the detection of the instance id equal to the label. Throws std::runtime_error naming the file when a view has no
// keypoints2d.json.
std::vector<smpl::JointObservation> person_observations(const Stage3Scene& s,
                                                        const std::vector<scene::InstanceMap>* maps, int label);

// The kinematic tree of a predicted person and its joints' rotations in the estimated frame (from its axis-angle
// global orientation and body pose, as the body model turns them).
smpl::Articulation articulation_of(const PersonOut& p, const smpl::BodyModel<float>& body);

// Moves a predicted person by a correction about its pelvis: joints, vertices and the SMPL parameters (the root
// turned, the scale multiplied, the translation so that the pelvis lands where the correction takes it). A pose
// correction first turns the body pose's local rotations and poses the body again (the pelvis stays).
void apply_correction(PersonOut& p, const smpl::BodyCorrection& c, const smpl::BodyModel<float>& body);

// person_fit over a scene's predicted persons (labels as in person_observations), through `cameras`; returns the
// cameras, refined jointly with the fitted persons when o.cameras (smpl::fit_cameras), otherwise as given.
std::vector<geom::Camera> fit_persons(std::vector<PersonOut>& persons, const Stage3Scene& s,
                                      std::span<const geom::Camera> cameras,
                                      const std::vector<scene::InstanceMap>* maps, const smpl::PersonFitOptions& o,
                                      const smpl::BodyModel<float>& body);

// One scene through the feed-forward pipeline, timed per stage (the bundle is already read).
struct InferredScene {
  Stage3Scene scene;
  std::vector<PersonOut> persons;                  // after person_fit (when on)
  std::vector<PersonOut> feed_forward_persons;     // before it
  std::vector<geom::Camera> cameras;               // refined (or the backbone's when refinement is off)
  std::vector<geom::Camera> feed_forward_cameras;  // before the person fit (which refines them with person_fit.cameras)
  nlohmann::json timing;
};

// Reconstruction (lifting, aggregation, sampling, the first decode) of a bundle, with its time in seconds (the
// registration of the views, when on, included: infer_scene moves it to refinement).
std::pair<Stage2Scene, double> reconstruct(const Stage3Options& o, const scene::SceneBundle& bundle,
                                           const std::string& dir);

// The rest of feed-forward inference on a reconstructed scene (`reconstruction_s`: the time reconstruct took).
InferredScene infer_scene(const Stage3Model& m, const smpl::BodyModel<float>& body, const Stage3Options& o,
                          Stage2Scene c, double reconstruction_s, ad::Tapef& tape);

// Every file of a scene's prediction folder: predictions.json, instance maps, meshes (OBJ), Gaussians (PLY),
// overlays (PNG) and timing.json.
// The overlay of view v (8-bit BGR): the predicted bodies as filled, outlined silhouettes with skeletons and ids over
// the image, drawn at 512 px or more on the long side; with the ground truth's 2D joints (gt/keypoints2d.json)
// in a panel beside it when the bundle has them for the view.
cv::Mat overlay_image(const InferredScene& r, const scene::SceneBundle& bundle, const smpl::SmplModelData& body,
                      std::size_t v);

void write_inferred(const std::string& dir, const InferredScene& r, const scene::SceneBundle& bundle,
                    const smpl::SmplModelData& body);

// The model of `o` (whose spec is the checkpoint's) with the stage-3 checkpoint's parameters.
Stage3Model load_for_inference(const Stage3Options& o, const std::string& checkpoint, Index F, Index G);

}  // namespace mvhr::train
