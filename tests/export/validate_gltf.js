// Validate a .glb/.gltf with the Khronos glTF validator (npm gltf-validator) and print its
// JSON report. Usage: node validate_gltf.js FILE (with NODE_PATH naming its node_modules).
const fs = require("fs");
const validator = require("gltf-validator");

const file = process.argv[2];
validator
  .validateBytes(new Uint8Array(fs.readFileSync(file)), { uri: file, maxIssues: 0 })
  .then((report) => process.stdout.write(JSON.stringify(report)))
  .catch((error) => {
    process.stderr.write(String(error));
    process.exit(1);
  });
