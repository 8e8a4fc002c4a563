// Validates JSON documents against a JSON Schema (draft 2020-12) with Ajv.
//
//   node validate-json.mjs SCHEMA.json DOC.json...
//
// Prints one JSON line per document ({file, valid, errors}) and exits 1 if
// any is invalid.

import { readFileSync } from "node:fs";
import Ajv2020 from "ajv/dist/2020.js";

const [schemaPath, ...docs] = process.argv.slice(2);
const ajv = new Ajv2020({ strict: false, allErrors: true });
for (const f of ["int8", "int16", "int32", "int64", "uint", "uint8", "uint16", "uint32", "uint64", "float", "double"]) {
  ajv.addFormat(f, true);
}
const validate = ajv.compile(JSON.parse(readFileSync(schemaPath, "utf8")));
let failed = false;
for (const file of docs) {
  let valid = false;
  let errors = [];
  try {
    valid = validate(JSON.parse(readFileSync(file, "utf8")));
    errors = valid ? [] : validate.errors.map((e) => `${e.instancePath} ${e.message}`);
  } catch (e) {
    errors = [`not JSON: ${e.message}`];
  }
  failed ||= !valid;
  console.log(JSON.stringify({ file, valid, errors }));
}
process.exit(failed ? 1 : 0);
