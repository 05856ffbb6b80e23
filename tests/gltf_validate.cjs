// Validates .glb files with the Khronos glTF Validator (npm package gltf-validator) and exits
// non-zero if any has an error or a warning. Used by .ci/run:
//   NODE_PATH=<folder>/node_modules node tests/gltf_validate.cjs out/model.glb [...]
const fs = require("fs");
const validator = require("gltf-validator");

async function main(files) {
  if (files.length === 0) {
    console.error("usage: node tests/gltf_validate.cjs FILE.glb [...]");
    process.exit(2);
  }
  let bad = 0;
  for (const file of files) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
      maxIssues: 100,
    });
    const i = report.issues;
    console.log(
      `${file}: ${i.numErrors} errors, ${i.numWarnings} warnings, ${i.numInfos} infos, ` +
        `${i.numHints} hints (validator ${report.validatorVersion})`
    );
    for (const m of i.messages) {
      if (m.severity <= 1) console.log(`  ${m.code} ${m.pointer || ""}: ${m.message}`);
    }
    if (i.numErrors > 0 || i.numWarnings > 0) bad += 1;
  }
  process.exit(bad > 0 ? 1 : 0);
}

main(process.argv.slice(2)).catch((e) => {
  console.error(`gltf_validate: ${e.message || e}`);
  process.exit(2);
});
