// Reads one MCAP file with @mcap/core (indexed reader: summary, chunk indexes, CRCs), decodes
// every message against its channel's schema as the file carries it (protobuf: protobufjs from
// the FileDescriptorSet; json: JSON.parse) and prints one JSON summary on stdout:
// {library, schemas: [{name, encoding}], channels: [{topic, messageEncoding, schema}],
//  compression: [...], counts: {topic: n}, decoded: {topic: n}, first: {topic: object}, errors}
// Usage: node read_mcap.mjs FILE.mcap
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { decompress } from "fzstd";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";

const file = await open(process.argv[2], "r");
const readable = {
  size: async () => BigInt((await file.stat()).size),
  read: async (offset, size) => {
    const buf = Buffer.alloc(Number(size));
    await file.read(buf, 0, Number(size), Number(offset));
    return buf;
  },
};
const reader = await McapIndexedReader.Initialize({
  readable,
  decompressHandlers: { zstd: (buffer, size) => decompress(buffer, new Uint8Array(Number(size))) },
});
const types = new Map();
for (const [id, schema] of reader.schemasById) {
  if (schema.encoding === "protobuf") {
    const set = descriptor.FileDescriptorSet.decode(schema.data);
    types.set(id, protobuf.Root.fromDescriptor(set).lookupType(schema.name));
  }
}
const out = {
  library: reader.header.library,
  schemas: [...reader.schemasById.values()].map((s) => ({ name: s.name, encoding: s.encoding })),
  channels: [...reader.channelsById.values()].map((c) => ({
    topic: c.topic, messageEncoding: c.messageEncoding,
    schema: c.schemaId ? reader.schemasById.get(c.schemaId).name : "",
  })),
  compression: [...new Set(reader.chunkIndexes.map((c) => c.compression))],
  counts: {}, decoded: {}, first: {}, errors: [],
};
for await (const m of reader.readMessages({ validateCrcs: true })) {
  const ch = reader.channelsById.get(m.channelId);
  out.counts[ch.topic] = (out.counts[ch.topic] ?? 0) + 1;
  let obj;
  try {
    if (ch.messageEncoding === "protobuf") {
      const type = types.get(ch.schemaId);
      const err = type.verify(type.decode(m.data));
      if (err) throw new Error(err);
      obj = type.toObject(type.decode(m.data), { longs: Number, defaults: true });
    } else if (ch.messageEncoding === "json") {
      obj = JSON.parse(new TextDecoder().decode(m.data));
    } else {
      continue;
    }
  } catch (e) {
    out.errors.push(`${ch.topic}: ${e.message}`);
    continue;
  }
  out.decoded[ch.topic] = (out.decoded[ch.topic] ?? 0) + 1;
  if (!(ch.topic in out.first)) out.first[ch.topic] = obj;
}
await file.close();
process.stdout.write(JSON.stringify(out) + "\n");
