// Checkpoints: named tensors (parameters, optimiser state) plus JSON trainer state in one checksummed file.
//
// File layout (little endian):
//   "MVHRCKPT" | u32 version (1) | u64 meta_len | meta JSON bytes | u32 n_tensors |
//   n × ( u32 name_len | name | u8 dtype (0 float32, 1 float64) | u8 rank | rank × i64 dims | data ) |
//   u32 CRC-32 of every preceding byte
// Tensor names: "param/<name>" for parameters, "optim/<param>/<state>" for optimiser state. The JSON holds the
// trainer state (step, RNG states, data cursor, schedule), the optimiser's name and step count, and the model
// config, so a resumed run continues exactly.
#pragma once

#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "autodiff/nn.h"
#include "autodiff/optim.h"
#include "autodiff/tensor.h"

namespace mvhr::ad {

struct CheckpointTensor {
  DType dtype = DType::kFloat32;
  Shape shape;
  std::vector<std::byte> data;
};

class Checkpoint {
 public:
  static constexpr std::uint32_t kVersion = 1;

  template <class T>
  void put(const std::string& name, const Tensor<T>& t);
  // Copies the stored tensor into `out`, which must have the stored shape and dtype; std::runtime_error naming
  // the tensor otherwise.
  template <class T>
  void get_into(const std::string& name, Tensor<T>& out) const;
  template <class T>
  Tensor<T> get(const std::string& name) const;
  bool has(const std::string& name) const { return tensors_.count(name) > 0; }
  const std::map<std::string, CheckpointTensor>& tensors() const { return tensors_; }

  nlohmann::json meta = nlohmann::json::object();

  // Atomic (temporary file + rename): a crash never leaves a half-written checkpoint at `path`.
  void save(const std::string& path) const;
  // Throws std::runtime_error naming the file: not a checkpoint, unsupported version, truncated, checksum mismatch.
  static Checkpoint load(const std::string& path);
  std::string source() const { return source_; }

 private:
  std::map<std::string, CheckpointTensor> tensors_;
  std::string source_;  // the file it was loaded from, for messages
};

// Saves every parameter ("param/...") and, when given, the optimiser state ("optim/...", meta["optimizer"]).
template <class T>
void save_parameters(Checkpoint& ckpt, const ParameterStore<T>& store);
template <class T>
void save_optimizer(Checkpoint& ckpt, Optimizer<T>& opt);

// Exact restore for --resume: the checkpoint must hold exactly the store's parameters with the same shapes
// (and the optimiser's state). Errors name the file and the tensor: missing, unexpected, shape or dtype mismatch.
template <class T>
void load_parameters_strict(const Checkpoint& ckpt, ParameterStore<T>& store);
template <class T>
void load_optimizer(const Checkpoint& ckpt, Optimizer<T>& opt);

// The trainer's own state, so a resumed run continues exactly: the step, named RNG states (std::mt19937_64 as
// text), the position in the data order (and the order itself when it is a shuffled permutation), the learning-rate
// schedule's description (the schedule is a pure function of the step; the description lets a resume check it is
// the same one), and free-form extras. Stored as meta["trainer"].
struct TrainerState {
  std::int64_t step = 0;
  std::map<std::string, std::string> rng;  // name → std::mt19937_64 state text
  std::int64_t data_cursor = 0;
  std::vector<std::int64_t> data_order;
  nlohmann::json schedule = nlohmann::json::object();
  nlohmann::json extra = nlohmann::json::object();
  bool operator==(const TrainerState&) const = default;
};
void save_trainer_state(Checkpoint& ckpt, const TrainerState& state);
// Throws std::runtime_error naming the file and the field when meta["trainer"] is missing or malformed.
TrainerState load_trainer_state(const Checkpoint& ckpt);
// std::mt19937_64 ↔ text (throws std::invalid_argument on bad text).
std::string rng_state(const std::mt19937_64& rng);
std::mt19937_64 rng_from_state(const std::string& text);

// Parameters-only load for chaining stages (init_from): copies every parameter whose name is in both; a shape
// mismatch on a shared name is an error. Returns the model's names not in the checkpoint (new) and the
// checkpoint's names not in the model (unused).
struct InitFromReport {
  std::vector<std::string> loaded, new_in_model, unused_in_checkpoint;
};
template <class T>
InitFromReport init_from(const Checkpoint& ckpt, ParameterStore<T>& store);

}  // namespace mvhr::ad
