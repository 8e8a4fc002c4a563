// A Foxglove WebSocket client (the protocol's reference client,
// @foxglove/ws-protocol, over the `ws` package) that does what Foxglove's
// "Open connection" does: connect, read the advertised channels, subscribe,
// decode every message and check it against its channel's JSON Schema.
//
//   node live-client.mjs ws://127.0.0.1:8765 SECONDS TOPIC...
//
// Retries the connection until SECONDS run out, collects messages for the
// rest of the time (or until the first topic has 50 messages, every other
// one message, and the server time has moved), prints one JSON summary
// line, exits 1 on a problem.

import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";
import Ajv2020 from "ajv/dist/2020.js";

const { FoxgloveClient } = wsProtocol;

const [url, secondsArg, ...topics] = process.argv.slice(2);
const deadline = Date.now() + Number(secondsArg) * 1000;
const ajv = new Ajv2020({ strict: false });
for (const f of ["int8", "int16", "int32", "int64", "uint", "uint8", "uint16", "uint32", "uint64", "float", "double"]) {
  ajv.addFormat(f, true);
}
const decoder = new TextDecoder();
const summary = { url, server: null, capabilities: [], advertised: [], topics: {}, times: [], problems: [] };

const subs = new Map();

// Handlers go on before the socket opens: the server sends its info and
// channels right after the handshake.
function attach(c) {
  c.on("serverInfo", (info) => {
    summary.server = info.name;
    summary.capabilities = info.capabilities;
  });
  c.on("time", (t) => {
    if (summary.times.length < 1000) summary.times.push(t.timestamp.toString());
  });
  c.on("advertise", (channels) => {
    for (const ch of channels) {
      summary.advertised.push(ch.topic);
      if (!topics.includes(ch.topic)) continue;
      let validate;
      try {
        validate = ajv.compile(JSON.parse(ch.schema));
      } catch (e) {
        summary.problems.push(`${ch.topic}: schema does not compile: ${e.message}`);
        continue;
      }
      const id = c.subscribe(ch.id);
      subs.set(id, { topic: ch.topic, validate, encoding: ch.encoding, schemaName: ch.schemaName });
      summary.topics[ch.topic] = { count: 0, schema: ch.schemaName, encoding: ch.encoding, first: null, last: null };
    }
  });
  c.on("message", ({ subscriptionId, timestamp, data }) => {
    const sub = subs.get(subscriptionId);
    if (!sub) return;
    const t = summary.topics[sub.topic];
    t.count += 1;
    t.first ??= timestamp.toString();
    t.last = timestamp.toString();
    let value;
    try {
      value = JSON.parse(decoder.decode(data));
    } catch (e) {
      if (summary.problems.length < 20) summary.problems.push(`${sub.topic}: not JSON: ${e.message}`);
      return;
    }
    if (!sub.validate(value) && summary.problems.length < 20) {
      summary.problems.push(`${sub.topic}: fails its schema: ${ajv.errorsText(sub.validate.errors)}`);
    }
    t.sample = value;
  });
}

function connect() {
  return new Promise((resolve) => {
    // The Foxglove SDK server speaks `foxglove.sdk.v1` (the same v1 messages
    // as the reference client's `foxglove.websocket.v1`), as Foxglove does;
    // LIVE_SUBPROTOCOL offers another (the bench takes both).
    const ws = new WebSocket(url, [process.env.LIVE_SUBPROTOCOL ?? "foxglove.sdk.v1"]);
    const client = new FoxgloveClient({ ws });
    attach(client);
    let opened = false;
    client.on("open", () => {
      opened = true;
      resolve(client);
    });
    client.on("error", () => {
      if (!opened) resolve(null);
    });
    client.on("close", () => {
      if (!opened) resolve(null);
    });
  });
}

let client = null;
while (!client && Date.now() < deadline) {
  client = await connect();
  if (!client) await new Promise((r) => setTimeout(r, 200));
}
if (!client) {
  summary.problems.push(`could not connect to ${url}`);
  console.log(JSON.stringify(summary));
  process.exit(1);
}

// 50 messages of the first topic, one of each other, ten server times.
const enough = () =>
  topics.every((tp, i) => (summary.topics[tp]?.count ?? 0) >= (i === 0 ? 50 : 1)) &&
  new Set(summary.times).size >= 10;
while (Date.now() < deadline && !enough()) {
  await new Promise((r) => setTimeout(r, 100));
}
client.close();
for (const tp of topics) {
  if (!summary.topics[tp]) summary.problems.push(`${tp}: not advertised`);
  else if (summary.topics[tp].count === 0) summary.problems.push(`${tp}: no message`);
}
console.log(JSON.stringify(summary));
process.exit(summary.problems.length ? 1 : 0);
