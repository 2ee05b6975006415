// Decode every message of an MCAP bag with Foxglove's own libraries and print JSON lines.
//
//   node tests/js/decode_bag.mjs <bag.mcap>
//
// Reads the file twice:
//  * McapStreamReader (@mcap/core) over the whole file, CRCs checked (chunks, data section,
//    summary): every record in file order; prints {"kind":"header"}, {"kind":"stream",...}
//    per message (topic, sequence, log time) and {"kind":"footer"} at the end.
//  * McapIndexedReader (@mcap/core, file access by @mcap/nodejs), readMessages with
//    validateCrcs: every channel's schema is parsed with @foxglove/rosmsg (ros2: true) and
//    every message decoded with MessageReader (@foxglove/rosmsg2-serialization); prints
//    {"kind":"channel",...} per channel and {"kind":"message",...} per message.
// Exit code 0 when all of it worked; any failure prints {"kind":"error"} and exits 1.
import { open, readFile } from "node:fs/promises";

import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";

function toPlain(value) {
  if (typeof value === "bigint") {
    return Number.isSafeInteger(Number(value)) ? Number(value) : value.toString();
  }
  if (ArrayBuffer.isView(value)) {
    return Array.from(value, toPlain);
  }
  if (Array.isArray(value)) {
    return value.map(toPlain);
  }
  if (value !== null && typeof value === "object") {
    const out = {};
    for (const [key, inner] of Object.entries(value)) {
      out[key] = toPlain(inner);
    }
    return out;
  }
  return value;
}

function emit(obj) {
  process.stdout.write(JSON.stringify(obj) + "\n");
}

async function streamPass(path, decompressHandlers) {
  const bytes = await readFile(path);
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(new Uint8Array(bytes.buffer, bytes.byteOffset, bytes.byteLength));
  const channels = new Map();
  let sawFooter = false;
  for (let record; (record = reader.nextRecord()); ) {
    switch (record.type) {
      case "Header":
        emit({ kind: "header", profile: record.profile, library: record.library });
        break;
      case "Channel":
        channels.set(record.id, record.topic);
        break;
      case "Message":
        emit({
          kind: "stream",
          topic: channels.get(record.channelId),
          sequence: record.sequence,
          log_time: record.logTime.toString(),
        });
        break;
      case "Footer":
        sawFooter = true;
        break;
      default:
        break;
    }
  }
  if (!reader.done()) {
    throw new Error("stream reader: the file ended before the footer (not finished?)");
  }
  emit({ kind: "footer", seen: sawFooter });
}

async function indexedPass(path, decompressHandlers) {
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({
      readable: new FileHandleReadable(handle),
      decompressHandlers,
    });
    const decoders = new Map();
    for (const channel of reader.channelsById.values()) {
      const schema = reader.schemasById.get(channel.schemaId);
      if (!schema) {
        throw new Error(`channel ${channel.topic} has no schema`);
      }
      const text = new TextDecoder().decode(schema.data);
      const definitions = parse(text, { ros2: true });
      decoders.set(channel.id, { reader: new MessageReader(definitions), schema });
      emit({
        kind: "channel",
        topic: channel.topic,
        type: schema.name,
        schema_encoding: schema.encoding,
        message_encoding: channel.messageEncoding,
        metadata: Object.fromEntries(channel.metadata),
        definitions: definitions.length,
      });
    }
    emit({
      kind: "statistics",
      message_count: Number(reader.statistics?.messageCount ?? -1n),
      chunk_count: reader.statistics?.chunkCount ?? -1,
      profile: reader.header.profile,
    });
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const { reader: decoder, schema } = decoders.get(message.channelId);
      const channel = reader.channelsById.get(message.channelId);
      const decoded = decoder.readMessage(message.data);
      emit({
        kind: "message",
        topic: channel.topic,
        type: schema.name,
        sequence: message.sequence,
        log_time: message.logTime.toString(),
        data_length: message.data.byteLength,
        read_length: decoder.lastReadByteLength(),
        trailing: Array.from(message.data.subarray(decoder.lastReadByteLength())),
        message: toPlain(decoded),
      });
    }
  } finally {
    await handle.close();
  }
}

async function main() {
  const path = process.argv[2];
  if (!path) {
    throw new Error("usage: node decode_bag.mjs <bag.mcap>");
  }
  const decompressHandlers = await loadDecompressHandlers();
  await streamPass(path, decompressHandlers);
  await indexedPass(path, decompressHandlers);
}

main().catch((error) => {
  emit({ kind: "error", message: String(error?.stack ?? error) });
  process.exit(1);
});
