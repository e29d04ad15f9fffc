// An independent Foxglove WebSocket client for tests/tests/foxglove.rs.
//
//   node client.js ws://HOST:PORT TIMEOUT_S [--stall]
//
// Connects with Foxglove's own client library, subscribes to every channel
// the server advertises, decodes each message with the schema it was
// advertised with (protobuf: the FileDescriptorSet, through protobufjs;
// json: JSON), and when the server closes the connection (the run ended)
// prints one JSON report on stdout: the channels, and every message
// received with its log time and the wall time it arrived. Camera pixels
// and the CBOR snapshot are reported by size only. Exits non-zero on a
// connection error, a message that does not decode, or the timeout.
//
// With --stall it is the worst client instead: it subscribes to every
// channel, then never reads from its socket again, and after TIMEOUT_S
// vanishes without closing the connection (exit 0, no report).

"use strict";

const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { WebSocket } = require("ws");
const protobuf = require("protobufjs");
const { FileDescriptorSet } = require("protobufjs/ext/descriptor");

const [url, timeoutArg, mode] = process.argv.slice(2);
if (!url) {
  console.error("usage: node client.js ws://HOST:PORT [TIMEOUT_S] [--stall]");
  process.exit(2);
}
const timeoutS = Number(timeoutArg ?? 60);
const stall = mode === "--stall";

// The foxglove SDK's servers speak the v1 protocol under this name.
const SUBPROTOCOL = "foxglove.sdk.v1";

const ws = new WebSocket(url, [SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const started = performance.now();
const channels = new Map(); // channel id → {topic, encoding, schemaName, schemaEncoding, decode}
const subscriptions = new Map(); // subscription id → channel id
const messages = {}; // topic → [{logTime, wallMs, msg}]
const times = []; // server time broadcasts (ns, as strings)
let serverInfo = null;
const problems = [];

function decoderFor(channel) {
  if (channel.encoding === "protobuf") {
    const bytes = Buffer.from(channel.schema, "base64");
    const root = protobuf.Root.fromDescriptor(FileDescriptorSet.decode(bytes));
    const type = root.lookupType(channel.schemaName);
    return (data) => {
      const decoded = type.toObject(type.decode(data), {
        longs: String,
        enums: String,
        defaults: true,
      });
      if (decoded.data !== undefined && channel.schemaName === "foxglove.RawImage") {
        decoded.data = { bytes: decoded.data.length };
      }
      return decoded;
    };
  }
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (data) => JSON.parse(text.decode(data));
  }
  // Self-describing encodings (the CBOR snapshot): size only.
  return (data) => ({ bytes: data.length });
}

client.on("serverInfo", (info) => {
  serverInfo = info;
});

client.on("advertise", (advertised) => {
  for (const channel of advertised) {
    let decode;
    try {
      decode = decoderFor(channel);
    } catch (e) {
      problems.push(`channel ${channel.topic}: cannot use its schema: ${e}`);
      continue;
    }
    channels.set(channel.id, { ...channel, decode });
    const subscription = client.subscribe(channel.id);
    subscriptions.set(subscription, channel.id);
    messages[channel.topic] = [];
  }
  if (stall) {
    ws.pause();
  }
});

client.on("message", ({ subscriptionId, timestamp, data }) => {
  const wallMs = performance.now() - started;
  const channel = channels.get(subscriptions.get(subscriptionId));
  if (!channel) {
    problems.push(`message on unknown subscription ${subscriptionId}`);
    return;
  }
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  try {
    messages[channel.topic].push({
      logTime: timestamp.toString(),
      wallMs,
      msg: channel.decode(bytes),
    });
  } catch (e) {
    problems.push(`${channel.topic}: message does not decode: ${e}`);
  }
});

client.on("time", ({ timestamp }) => {
  times.push(timestamp.toString());
});

client.on("error", (e) => {
  console.error(`connection error: ${e?.message ?? e}`);
  process.exit(1);
});

client.on("close", () => {
  clearTimeout(timer);
  const report = {
    serverInfo: serverInfo && {
      name: serverInfo.name,
      capabilities: serverInfo.capabilities,
    },
    channels: [...channels.values()].map((c) => ({
      topic: c.topic,
      encoding: c.encoding,
      schemaName: c.schemaName,
      schemaEncoding: c.schemaEncoding,
    })),
    messages,
    times,
    problems,
  };
  // Exit only once written: a pipe takes large writes asynchronously.
  process.stdout.write(JSON.stringify(report), () =>
    process.exit(problems.length === 0 ? 0 : 1),
  );
});

const timer = setTimeout(() => {
  if (stall) {
    process.exit(0);
  }
  console.error(`the server did not close the connection within ${timeoutS} s`);
  process.exit(1);
}, timeoutS * 1000);
