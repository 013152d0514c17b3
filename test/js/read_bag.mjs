// Decode an MCAP file with Foxglove's TypeScript stack and print it as JSON (stdout).
//
//   node test/js/read_bag.mjs [--stream] FILE.mcap
//
// Default: McapIndexedReader (needs the summary/footer; validates the summary CRC and every
// chunk CRC).  --stream: McapStreamReader over the whole file (CRC validation on), which also
// reads a file cut short by a crash; "complete" tells whether it reached the end magic.
// Output: {mode, complete, profile, library, channels[], metadata[], messages[]}; each
// message is {topic, logTime, publishTime, data} with times as decimal ns strings.
import { open, readFile } from "node:fs/promises";

import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { decompress } from "fzstd";

const decompressHandlers = {
  zstd: (buffer, decompressedSize) => decompress(buffer, new Uint8Array(Number(decompressedSize))),
};

function jsonValue(_key, value) {
  if (typeof value === "bigint") return value.toString();
  if (ArrayBuffer.isView(value)) return Array.from(value); // float64[] etc. come as typed arrays
  if (typeof value === "number" && !Number.isFinite(value)) return String(value);
  return value;
}

function makeDecoder(channel, schema) {
  if (channel.messageEncoding !== "cdr" || schema?.encoding !== "ros2msg") {
    const enc = `${channel.messageEncoding}/${schema?.encoding}`;
    throw new Error(`${channel.topic}: unsupported encoding ${enc}`);
  }
  const text = new TextDecoder().decode(schema.data);
  const reader = new MessageReader(parse(text, { ros2: true }));
  return (data) => reader.readMessage(data);
}

function channelInfo(channel, schema) {
  return {
    id: channel.id,
    topic: channel.topic,
    messageEncoding: channel.messageEncoding,
    schemaName: schema?.name,
    schemaEncoding: schema?.encoding,
    metadata: Object.fromEntries(channel.metadata),
  };
}

async function readIndexed(path) {
  const handle = await open(path, "r");
  try {
    const size = BigInt((await handle.stat()).size);
    const readable = {
      size: async () => size,
      read: async (offset, length) => {
        const buf = new Uint8Array(Number(length));
        const { bytesRead } = await handle.read(buf, 0, buf.length, Number(offset));
        if (bytesRead !== buf.length) throw new Error(`short read at ${offset}`);
        return buf;
      },
    };
    const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
    const out = { mode: "indexed", complete: true, profile: reader.header.profile,
      library: reader.header.library, channels: [], metadata: [], messages: [] };
    const decoders = new Map();
    for (const [id, channel] of reader.channelsById) {
      const schema = reader.schemasById.get(channel.schemaId);
      out.channels.push(channelInfo(channel, schema));
      decoders.set(id, makeDecoder(channel, schema));
    }
    for await (const m of reader.readMetadata()) {
      out.metadata.push({ name: m.name, metadata: Object.fromEntries(m.metadata) });
    }
    for await (const msg of reader.readMessages({ validateCrcs: true })) {
      out.messages.push({ topic: reader.channelsById.get(msg.channelId).topic,
        logTime: msg.logTime, publishTime: msg.publishTime,
        data: decoders.get(msg.channelId)(msg.data) });
    }
    return out;
  } finally {
    await handle.close();
  }
}

async function readStream(path) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(await readFile(path));
  const out = { mode: "stream", complete: false, profile: undefined, library: undefined,
    channels: [], metadata: [], messages: [] };
  const schemas = new Map();
  const channels = new Map();
  for (let rec; (rec = reader.nextRecord()); ) {
    if (rec.type === "Header") {
      out.profile = rec.profile;
      out.library = rec.library;
    } else if (rec.type === "Schema") {
      schemas.set(rec.id, rec);
    } else if (rec.type === "Channel" && !channels.has(rec.id)) {
      const schema = schemas.get(rec.schemaId);
      channels.set(rec.id, { channel: rec, decode: makeDecoder(rec, schema) });
      out.channels.push(channelInfo(rec, schema));
    } else if (rec.type === "Metadata") {
      out.metadata.push({ name: rec.name, metadata: Object.fromEntries(rec.metadata) });
    } else if (rec.type === "Message") {
      const { channel, decode } = channels.get(rec.channelId);
      out.messages.push({ topic: channel.topic, logTime: rec.logTime, publishTime: rec.publishTime,
        data: decode(rec.data) });
    }
  }
  out.complete = reader.done();
  out.messages.sort((a, b) => (a.logTime < b.logTime ? -1 : a.logTime > b.logTime ? 1 : 0));
  return out;
}

const args = process.argv.slice(2);
const stream = args[0] === "--stream";
const file = stream ? args[1] : args[0];
if (!file) {
  console.error("usage: node read_bag.mjs [--stream] FILE.mcap");
  process.exit(2);
}
const result = await (stream ? readStream(file) : readIndexed(file));
process.stdout.write(JSON.stringify(result, jsonValue));
