// Connects to a running tilt3d-viz with Foxglove's own WebSocket client
// (@foxglove/ws-protocol), subscribes to one channel and waits for messages.
//
//   node ws_client.mjs ws://127.0.0.1:PORT /tilt3d/map/elevation MIN_MESSAGES TIMEOUT_S
//
// Prints one JSON line with what it saw; exits 0 once MIN_MESSAGES messages
// arrived whose payload parses as a foxglove.Grid of 100 columns (for a
// Grid channel) — 1 otherwise (timeout, channel never advertised, bad data).
// tests/tests/viz.rs runs it while the group runs.

import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

// The package is CommonJS: its classes come through the default export.
const { FoxgloveClient } = wsProtocol;

const [url, topic, minArg, timeoutArg] = process.argv.slice(2);
if (!url || !topic) {
  console.error("usage: node ws_client.mjs URL TOPIC [MIN_MESSAGES] [TIMEOUT_S]");
  process.exit(2);
}
const minMessages = Number(minArg ?? 5);
const timeoutS = Number(timeoutArg ?? 20);

// Minimal protobuf wire reader: the top-level fields of a message as
// {number: [values]} (varint → BigInt, fixed32 → the 4 bytes as uint32,
// fixed64 → 8 bytes, length-delimited → Uint8Array).
function protoFields(bytes) {
  const out = {};
  let i = 0;
  const varint = () => {
    let v = 0n;
    let shift = 0n;
    for (;;) {
      if (i >= bytes.length) throw new Error("truncated varint");
      const b = bytes[i++];
      v |= BigInt(b & 0x7f) << shift;
      if ((b & 0x80) === 0) return v;
      shift += 7n;
    }
  };
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  while (i < bytes.length) {
    const key = Number(varint());
    const field = key >> 3;
    const wire = key & 7;
    let value;
    if (wire === 0) value = varint();
    else if (wire === 1) {
      value = view.getBigUint64(i, true);
      i += 8;
    } else if (wire === 2) {
      const n = Number(varint());
      if (i + n > bytes.length) throw new Error("truncated bytes field");
      value = bytes.subarray(i, i + n);
      i += n;
    } else if (wire === 5) {
      value = view.getUint32(i, true);
      i += 4;
    } else throw new Error(`unsupported wire type ${wire}`);
    (out[field] ??= []).push(value);
  }
  return out;
}

const seen = { url, topic, advertised: [], schemaName: null, messages: 0, valid: 0, columnCount: null, dataBytes: null };
const finish = (code, why) => {
  seen.result = why;
  console.log(JSON.stringify(seen));
  try {
    client?.close();
  } catch {
    // already closed
  }
  process.exit(code);
};

// The Foxglove SDK's server names the protocol `foxglove.sdk.v1` (the
// client's own name for it, `foxglove.websocket.v1`, is no longer accepted);
// with inline schemas in its advertisements it is the wire format this
// client speaks.
const SUBPROTOCOLS = ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL];
let client = null;
let opened = false;
let subscription = null;
const deadline = Date.now() + timeoutS * 1000;
setTimeout(() => finish(1, `timeout after ${timeoutS} s`), timeoutS * 1000);

// The server may not listen yet when the group starts: retry connecting
// until the deadline; once connected, an error or a close is a failure.
function connect() {
  client = new FoxgloveClient({ ws: new WebSocket(url, SUBPROTOCOLS) });
  client.on("open", () => {
    opened = true;
  });
  client.on("error", (e) => {
    if (opened) finish(1, `connection error: ${e?.message ?? e}`);
    else if (Date.now() + 300 < deadline) setTimeout(connect, 250);
    else finish(1, `cannot connect: ${e?.message ?? e}`);
  });
  client.on("close", () => {
    if (opened) finish(1, "server closed the connection");
  });
  client.on("advertise", (channels) => {
    for (const ch of channels) {
      seen.advertised.push(ch.topic);
      if (ch.topic === topic && subscription === null) {
        seen.schemaName = ch.schemaName;
        subscription = client.subscribe(ch.id);
      }
    }
  });
  client.on("message", onMessage);
}

function onMessage({ subscriptionId, data }) {
  if (subscriptionId !== subscription) return;
  seen.messages += 1;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  if (seen.schemaName === "foxglove.Grid") {
    // foxglove.Grid: 4 column_count (fixed32), 6 row_stride, 7 cell_stride, 9 data.
    const f = protoFields(bytes);
    seen.columnCount = f[4]?.[0] ?? null;
    seen.dataBytes = f[9]?.[0]?.length ?? null;
    const rowStride = f[6]?.[0];
    if (seen.columnCount === 100 && seen.dataBytes === 100 * rowStride && rowStride > 0) seen.valid += 1;
  } else if (bytes.length > 0) {
    seen.valid += 1;
  }
  if (seen.valid >= minMessages) finish(0, "ok");
}

connect();
