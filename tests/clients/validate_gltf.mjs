// Runs the Khronos glTF validator on a .glb; exits 1 when it reports any error.
// usage: node validate_gltf.mjs NODE_MODULES_DIR FILE.glb
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import path from "node:path";

const [modules, file] = process.argv.slice(2);
const require = createRequire(path.join(path.resolve(modules), "noop.js"));
const validator = require("gltf-validator");
const report = await validator.validateBytes(new Uint8Array(readFileSync(file)));
const issues = report.issues;
console.log(`${file}: glTF validator ${report.validatorVersion}: ${issues.numErrors} errors, ` +
            `${issues.numWarnings} warnings, ${issues.numInfos} infos`);
for (const m of issues.messages) {
  if (m.severity <= 1) console.log(`  ${m.severity === 0 ? "error" : "warning"} ${m.code}: ${m.message} (${m.pointer ?? ""})`);
}
process.exit(issues.numErrors === 0 ? 0 : 1);
