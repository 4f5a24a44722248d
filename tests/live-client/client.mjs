// A viewer of `shoal run --live`, built on Foxglove's own protocol implementation
// (@foxglove/ws-protocol) under Node, as the end-to-end test uses it:
//
//   node client.mjs ws://127.0.0.1:PORT /vehicle/1/pose
//
// Connects (subprotocol `foxglove.sdk.v1`), takes the channels the server advertises, subscribes to TOPIC, decodes each message
// with the protobuf schema the server advertised for it (protobufjs reads the FileDescriptorSet),
// and when the server closes the connection prints one JSON document on stdout:
//   {"channels": [{"topic", "encoding", "schemaName", "schemaEncoding"}, ...],
//    "messages": [{"log_time_ns", "stamp_ns", "frame_id", "position": [x, y, z],
//                  "orientation": [x, y, z, w]}, ...]}   (numbers as decimal strings)
// It gives up after DEADLINE_S (default 120) seconds, printing what it has and exiting 2.

// The package is CommonJS: its named exports come through the default one under Node's ESM.
import wsProtocol from "@foxglove/ws-protocol";
import protobuf from "protobufjs";
import "protobufjs/ext/descriptor/index.js";
import WebSocket from "ws";

const [url, topic, deadlineArg] = process.argv.slice(2);
if (!url || !topic) {
  console.error("usage: node client.mjs URL TOPIC [DEADLINE_S]");
  process.exit(64);
}

const channels = [];
const messages = [];
let type = null;
let subscription = null;
let done = false;

function finish(code, why) {
  if (done) return;
  done = true;
  if (why) console.error(why);
  process.stdout.write(JSON.stringify({ channels, messages }) + "\n", () => process.exit(code));
}

const timer = setTimeout(() => finish(2, `deadline: ${deadlineArg ?? 120} s`), 1000 * Number(deadlineArg ?? 120));
timer.unref();

const { FoxgloveClient } = wsProtocol;

// Foxglove's SDK serves the v1 protocol under its new name, `foxglove.sdk.v1` (the same messages
// as `foxglove.websocket.v1`, which this package's SUPPORTED_SUBPROTOCOL still names and the SDK
// refuses); FoxgloveClient takes the subprotocol from the socket it is given. Not
// `foxglove.sdk.v1.1`: its advertisements reference a schema table this package does not read.
const client = new FoxgloveClient({
  ws: new WebSocket(url, ["foxglove.sdk.v1"]),
});

client.on("advertise", (advertised) => {
  for (const ch of advertised) {
    channels.push({
      topic: ch.topic,
      encoding: ch.encoding,
      schemaName: ch.schemaName,
      schemaEncoding: ch.schemaEncoding ?? null,
    });
    if (ch.topic === topic && subscription === null) {
      if (ch.encoding !== "protobuf" || ch.schemaEncoding !== "protobuf") {
        finish(3, `${topic}: encoding ${ch.encoding}, schema encoding ${ch.schemaEncoding}`);
        return;
      }
      const root = protobuf.Root.fromDescriptor(Buffer.from(ch.schema, "base64"));
      type = root.lookupType(ch.schemaName);
      subscription = client.subscribe(ch.id);
    }
  }
});

client.on("message", ({ subscriptionId, timestamp, data }) => {
  if (subscriptionId !== subscription || type === null) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  const m = type.toObject(type.decode(bytes), { longs: String, defaults: true });
  const p = m.pose.position;
  const q = m.pose.orientation;
  const stamp = BigInt(m.timestamp.seconds) * 1000000000n + BigInt(m.timestamp.nanos);
  messages.push({
    log_time_ns: timestamp.toString(),
    stamp_ns: stamp.toString(),
    frame_id: m.frameId ?? m.frame_id,
    // As strings, in JavaScript's shortest round-trip form: the test parses them exactly
    // (serde_json's default float parsing may be off by an ulp).
    position: [p.x, p.y, p.z].map(String),
    orientation: [q.x, q.y, q.z, q.w].map(String),
  });
});

client.on("error", (e) => console.error(`client error: ${e?.message ?? e}`));
client.on("close", () => finish(0));
