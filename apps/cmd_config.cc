// mvhr config: load a YAML config, apply key=value overrides, bind it to a schema and print the resolved YAML.
#include <iostream>

#include "apps/args.h"
#include "apps/commands.h"
#include "apps/schemas.h"
#include "train/config.h"

namespace mvhr::cli {

int cmd_config(std::span<const std::string> args) {
  std::string schema_list;
  for (const SchemaInfo& s : schemas())
    schema_list += "  " + std::string(s.name) + "  " + std::string(s.summary) + "\n";
  ArgParser parser("mvhr config",
                   "Loads a YAML config, applies key=value overrides, checks every key, type and constraint against "
                   "an options schema,\nand prints the fully resolved configuration (every field, defaults "
                   "included) with its hash. Without --config\nit prints the schema's defaults.");
  parser.option("config", "FILE", "YAML configuration file")
      .option("schema", "NAME", "options schema to check against", "train")
      .flag("comments", "annotate every key with its help text and constraints")
      .flag("hash", "print only the config hash (16 hex digits)")
      .overrides()
      .epilog("schemas:\n" + schema_list);
  const ParsedArgs a = parser.parse(args);
  if (a.help_requested()) return print_help(parser);

  const std::string& schema_name = a.get("schema");
  const SchemaInfo* schema = find_schema(schema_name);
  if (schema == nullptr) throw UsageError("unknown schema '" + schema_name + "'; known schemas: " + schema_names());

  ConfigTree tree;
  if (auto path = a.get_optional("config")) {
    tree = load_config_file(*path);
  } else {
    tree.source = "defaults";
  }
  apply_overrides(tree, a.overrides());
  const bool defaults = !a.get_optional("config") && a.overrides().empty() && schema->defaults;
  const std::string plain = defaults ? schema->defaults(false) : schema->resolve(tree, false);
  const std::string hash = fnv1a64_hex(plain);
  if (a.flag("hash")) {
    std::cout << hash << "\n";
    return 0;
  }
  std::cout << "# mvhr config: schema " << schema->name << ", source " << tree.source
            << (a.overrides().empty() ? "" : " + command line") << ", hash " << hash << "\n";
  std::cout << (!a.flag("comments") ? plain : defaults ? schema->defaults(true) : schema->resolve(tree, true));
  std::cout.flush();
  return 0;
}

}  // namespace mvhr::cli
