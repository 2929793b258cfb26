// Validates glTF binaries with the Khronos glTF validator: `node validate.mjs FILE.glb...`.
// Prints each file's error / warning / info counts and its messages; exits 1 when any file has
// an error (warnings are printed, not failed on), 2 on a file it cannot read.
import { readFileSync } from "node:fs";
import validator from "gltf-validator";

let failed = false;
for (const path of process.argv.slice(2)) {
  let bytes;
  try {
    bytes = new Uint8Array(readFileSync(path));
  } catch (e) {
    console.error(`${path}: ${e.message}`);
    process.exit(2);
  }
  const report = await validator.validateBytes(bytes, { uri: path, maxIssues: 100 });
  const { numErrors, numWarnings, numInfos, messages } = report.issues;
  console.log(`${path}: ${numErrors} errors, ${numWarnings} warnings, ${numInfos} infos`);
  for (const m of messages) {
    console.log(`  ${["error", "warning", "info", "hint"][m.severity]} ${m.code} ${m.pointer ?? ""}: ${m.message}`);
  }
  failed ||= numErrors > 0;
}
process.exit(failed ? 1 : 0);
