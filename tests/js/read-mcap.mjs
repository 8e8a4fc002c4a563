// Reads MCAP files the way Foxglove does: `McapIndexedReader` (summary,
// chunk indexes and message indexes) with `@mcap/support`'s decompression,
// then `readMessages()` over the whole file. Every JSON message is checked
// against its channel's JSON Schema (Ajv, draft 2020-12), `log_time` must
// not go back on any channel, and the counts must match the summary.
//
//   node read-mcap.mjs FILE.mcap...
//
// Prints one JSON line per file (topics with counts and log_time spans,
// metadata names, problems) and exits 1 if any file has a problem.

import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";
import Ajv2020 from "ajv/dist/2020.js";
import foxgloveSchemas from "@foxglove/schemas/jsonschema.js";

const decompressHandlers = await loadDecompressHandlers();

// The rules of Foxglove's JSON Schema reader (the one that turns a channel's
// schema into message paths for Plot, Raw Messages...): objects have
// "type": "object" and "properties", each field one type, no $ref, oneOf
// only of numeric constants. Returns the first field it would refuse.
function foxgloveRefuses(schema, path = "") {
  if (schema.type !== "object") return `${path || "root"}: not "type": "object"`;
  if (typeof schema.properties !== "object") return `${path || "root"}: object without properties`;
  for (const [name, field] of Object.entries(schema.properties)) {
    const p = `${path}.${name}`;
    if (Array.isArray(field.oneOf)) {
      if (!field.oneOf.every((a) => typeof a.const === "number")) return `${p}: oneOf of non-numbers`;
      continue;
    }
    if (field.$ref || field.anyOf || field.allOf) return `${p}: $ref/anyOf/allOf`;
    switch (field.type) {
      case "boolean":
      case "string":
      case "number":
      case "integer":
        break;
      case "object": {
        const r = foxgloveRefuses(field, p);
        if (r) return r;
        break;
      }
      case "array": {
        const items = field.items ?? {};
        if (items.type === "object") {
          const r = foxgloveRefuses(items, p);
          if (r) return r;
        } else if (!["boolean", "string", "number", "integer"].includes(items.type)) {
          return `${p}: array items of type ${JSON.stringify(items.type)}`;
        }
        break;
      }
      default:
        return `${p}: type ${JSON.stringify(field.type)}`;
    }
  }
  return null;
}

// Foxglove's own schemas (npm @foxglove/schemas), by schema name.
const official = new Map(Object.values(foxgloveSchemas).map((s) => [s.title, s]));
const textDecoder = new TextDecoder();

async function readFile(path) {
  const problems = [];
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({
      readable: new FileHandleReadable(handle),
      decompressHandlers,
    });
    const ajv = new Ajv2020({ strict: false, allErrors: false });
    // schemars' integer widths and float kinds: informative, not checked
    // here (the numeric ranges are in `minimum` / `maximum`).
    for (const f of ["int8", "int16", "int32", "int64", "uint", "uint8", "uint16", "uint32", "uint64", "float", "double"]) {
      ajv.addFormat(f, true);
    }
    const validators = new Map();
    for (const [id, channel] of reader.channelsById) {
      const schema = reader.schemasById.get(channel.schemaId);
      if (channel.messageEncoding === "json") {
        if (!schema || schema.encoding !== "jsonschema") {
          problems.push(`${channel.topic}: json channel without a jsonschema`);
          continue;
        }
        try {
          const parsed = JSON.parse(textDecoder.decode(schema.data));
          const refused = foxgloveRefuses(parsed);
          if (refused) problems.push(`${channel.topic}: Foxglove cannot read schema ${schema.name}: ${refused}`);
          const checks = [ajv.compile(parsed)];
          // A schema named like one of Foxglove's must also pass Foxglove's own.
          if (official.has(schema.name)) checks.push(ajv.compile(official.get(schema.name)));
          validators.set(id, checks);
        } catch (e) {
          problems.push(`${channel.topic}: schema ${schema.name} does not compile: ${e.message}`);
        }
      }
    }
    const topics = {};
    const lastLog = new Map();
    let messages = 0;
    for await (const msg of reader.readMessages()) {
      messages += 1;
      const channel = reader.channelsById.get(msg.channelId);
      const topic = channel.topic;
      const t = (topics[topic] ??= {
        count: 0,
        first_log_time: msg.logTime.toString(),
        last_log_time: "0",
        schema: reader.schemasById.get(channel.schemaId)?.name ?? null,
      });
      t.count += 1;
      t.last_log_time = msg.logTime.toString();
      const last = lastLog.get(msg.channelId);
      if (last !== undefined && msg.logTime < last && problems.length < 20) {
        problems.push(`${topic}: log_time goes back from ${last} to ${msg.logTime}`);
      }
      lastLog.set(msg.channelId, msg.logTime);
      const checks = validators.get(msg.channelId);
      if (checks) {
        let value;
        try {
          value = JSON.parse(textDecoder.decode(msg.data));
        } catch (e) {
          problems.push(`${topic}: message ${t.count} is not JSON: ${e.message}`);
          continue;
        }
        for (const validate of checks) {
          if (!validate(value) && problems.length < 20) {
            problems.push(
              `${topic}: message ${t.count} fails ${validate.schema.$comment ? "Foxglove's" : "its"} schema: ${ajv.errorsText(validate.errors)}: ${JSON.stringify(value).slice(0, 300)}`,
            );
          }
        }
      }
    }
    const stats = reader.statistics;
    if (!stats) {
      problems.push("no statistics record in the summary");
    } else {
      if (stats.messageCount !== BigInt(messages)) {
        problems.push(`summary says ${stats.messageCount} messages, readMessages gave ${messages}`);
      }
      for (const [id, count] of stats.channelMessageCounts) {
        const topic = reader.channelsById.get(id)?.topic;
        const got = topics[topic]?.count ?? 0;
        if (BigInt(got) !== count) {
          problems.push(`${topic}: summary says ${count} messages, readMessages gave ${got}`);
        }
      }
    }
    const metadata = {};
    for (const m of reader.metadataIndexes) {
      // The last record of a name wins (as Foxglove's data platform reads it).
      for await (const rec of reader.readMetadata({ name: m.name })) {
        metadata[m.name] = Object.fromEntries(rec.metadata);
      }
    }
    return {
      file: path,
      profile: reader.header.profile,
      messages,
      message_start_time: stats?.messageStartTime.toString(),
      message_end_time: stats?.messageEndTime.toString(),
      chunks: reader.chunkIndexes.length,
      topics,
      metadata,
      problems,
    };
  } catch (e) {
    return { file: path, problems: [`cannot read: ${e.message}`] };
  } finally {
    await handle.close();
  }
}

let failed = false;
for (const path of process.argv.slice(2)) {
  const result = await readFile(path);
  failed ||= result.problems.length > 0;
  console.log(JSON.stringify(result));
}
process.exit(failed ? 1 : 0);
