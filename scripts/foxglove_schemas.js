// Print Foxglove's published JSON Schemas (npm @foxglove/schemas) as one
// JSON object, by schema name ("foxglove.LocationFix": {...}), for
// check_mcap.py --foxglove-schemas.
//   node scripts/foxglove_schemas.js NODE_MODULES_DIR > schemas.json
"use strict";
const path = require("path");
const schemas = require(path.resolve(process.argv[2], "@foxglove/schemas/jsonschema"));
const out = {};
for (const s of Object.values(schemas)) {
  if (s && typeof s.title === "string" && s.title.startsWith("foxglove.")) out[s.title] = s;
}
process.stdout.write(JSON.stringify(out));
