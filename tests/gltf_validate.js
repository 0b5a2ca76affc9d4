// node gltf_validate.js VALIDATOR_PACKAGE_DIR FILE.gltf ...
// Validates each glTF file with the Khronos glTF validator (npm "gltf-validator", its
// validateBytes API), external buffers included, and prints one JSON object: the
// validator's version and, per file, its report (issues with their codes and pointers).
"use strict";
const fs = require("fs");
const path = require("path");

const [validatorDir, ...files] = process.argv.slice(2);
if (!validatorDir || files.length === 0) {
    console.error("usage: node gltf_validate.js VALIDATOR_PACKAGE_DIR FILE.gltf ...");
    process.exit(2);
}
const validator = require(path.resolve(validatorDir));

async function validate(file) {
    const asset = new Uint8Array(fs.readFileSync(file));
    return validator.validateBytes(asset, {
        uri: path.basename(file),
        maxIssues: 0, // every issue
        writeTimestamp: false,
        externalResourceFunction: (uri) => new Promise((resolve, reject) => {
            fs.readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)),
                        (err, data) => (err ? reject(err.toString()) : resolve(new Uint8Array(data))));
        }),
    });
}

(async () => {
    const reports = {};
    for (const file of files) {
        reports[file] = await validate(file);
    }
    process.stdout.write(JSON.stringify({version: validator.version(), reports}) + "\n");
})().catch((error) => {
    console.error(String(error));
    process.exit(1);
});
