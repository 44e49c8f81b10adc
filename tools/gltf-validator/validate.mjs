// Validate glTF/GLB files with the Khronos glTF-Validator; prints one JSON report per file.
// Usage: node validate.mjs FILE...   (exit 0; the caller reads numErrors / numWarnings)
import { readFile } from "node:fs/promises";
import { validateBytes } from "gltf-validator";

const reports = {};
for (const path of process.argv.slice(2)) {
  const bytes = new Uint8Array(await readFile(path));
  const report = await validateBytes(bytes, { maxIssues: 100 });
  reports[path] = {
    numErrors: report.issues.numErrors,
    numWarnings: report.issues.numWarnings,
    numInfos: report.issues.numInfos,
    messages: report.issues.messages,
  };
}
process.stdout.write(JSON.stringify(reports));
