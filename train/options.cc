#include "train/options.h"

namespace mvhr {

std::string TrainOptions::validate() const {
  if (warmup_steps > steps) {
    return config_violation("warmup_steps", warmup_steps, "warmup_steps <= steps (" + std::to_string(steps) + ")");
  }
  return "";
}

}  // namespace mvhr
