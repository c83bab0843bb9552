// The Options schemas a config file can be checked against ("mvhr config --schema NAME"), as an explicit table.
#pragma once

#include <span>
#include <string>
#include <string_view>

#include "train/config.h"

namespace mvhr::cli {

struct SchemaInfo {
  std::string_view name;
  std::string_view summary;
  // Binds `tree` to the schema's Options (ConfigError on any problem) and returns to_yaml of the result.
  std::string (*resolve)(const ConfigTree& tree, bool with_help);
  // The schema's defaults as YAML without checking them (a stage's init_from has no default, so the defaults do
  // not bind); nullptr: resolve an empty document instead.
  std::string (*defaults)(bool with_help) = nullptr;
};

// The resolve function of an Options type: default-construct, bind, dump.
template <class Options>
std::string resolve_as(const ConfigTree& tree, bool with_help) {
  Options options;
  bind(tree, options);
  return to_yaml(options, with_help);
}

template <class Options>
std::string defaults_of(bool with_help) {
  return to_yaml(Options{}, with_help);
}

std::span<const SchemaInfo> schemas();                 // defined in apps/schemas.cc
const SchemaInfo* find_schema(std::string_view name);  // nullptr if unknown
std::string schema_names();                            // "train, ..." for messages

}  // namespace mvhr::cli
