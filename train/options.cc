#include "train/options.h"

namespace mvhr {

std::string_view to_string(Schedule s) {
  switch (s) {
    case Schedule::kConstant:
      return "constant";
    case Schedule::kStep:
      return "step";
    case Schedule::kCosine:
      return "cosine";
  }
  return "?";
}

bool from_string(std::string_view text, Schedule& out) {
  if (text == "constant") {
    out = Schedule::kConstant;
  } else if (text == "step") {
    out = Schedule::kStep;
  } else if (text == "cosine") {
    out = Schedule::kCosine;
  } else {
    return false;
  }
  return true;
}

std::string TrainOptions::validate() const {
  if (warmup_steps > steps) {
    return config_violation("warmup_steps", warmup_steps, "warmup_steps <= steps (" + std::to_string(steps) + ")");
  }
  return "";
}

}  // namespace mvhr
