// Validates the GLB files named on the command line with the Khronos glTF-Validator; prints one JSON
// report per file: {errors, warnings, messages: ["CODE pointer", ...]} (errors and warnings only).
const fs = require("fs");
const validator = require("gltf-validator");

(async () => {
  for (const path of process.argv.slice(2)) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(path)));
    const messages = report.issues.messages.filter((m) => m.severity <= 1).map((m) => `${m.code} ${m.pointer}`);
    console.log(JSON.stringify({ errors: report.issues.numErrors, warnings: report.issues.numWarnings, messages }));
  }
})();
