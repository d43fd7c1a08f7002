// Writes the official Foxglove JSON schemas of @foxglove/schemas as one JSON object
// {"FrameTransforms": {...}, "SceneUpdate": {...}, ...} to the file named by argv[2].
const schemas = require("@foxglove/schemas/jsonschema");
require("fs").writeFileSync(process.argv[2], JSON.stringify(schemas));
