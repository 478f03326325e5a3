// A second, independent MCAP reader: the TypeScript @mcap/core, streaming (all CRCs checked)
// and indexed (summary, chunk and message indexes). Prints one JSON document on stdout.
//   node read_mcap.mjs FILE.mcap
import { readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { decompress } from "fzstd";

const decompressHandlers = {
  zstd: (buffer, size) => decompress(buffer, new Uint8Array(Number(size))),
};

const bytes = new Uint8Array(await readFile(process.argv[2]));

// 1. stream: every record in file order, chunk CRCs validated
const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
stream.append(bytes);
const channels = new Map();
const schemas = new Map();
const streamed = {};
const metadata = {};
let dataEnd = null;
for (let record; (record = stream.nextRecord()); ) {
  if (record.type === "Schema") schemas.set(record.id, record);
  else if (record.type === "Channel") channels.set(record.id, record);
  else if (record.type === "Message") {
    const topic = channels.get(record.channelId).topic;
    streamed[topic] = (streamed[topic] ?? 0) + 1;
  } else if (record.type === "Metadata") metadata[record.name] = Object.fromEntries(record.metadata);
  else if (record.type === "DataEnd") dataEnd = record.dataSectionCrc;
}
if (!stream.done()) throw new Error("stream reader did not reach the footer");

// 2. indexed: through the summary, the way Foxglove opens a file
const readable = {
  size: async () => BigInt(bytes.length),
  read: async (offset, size) => bytes.subarray(Number(offset), Number(offset + size)),
};
const indexed = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const viaIndex = {};
for await (const message of indexed.readMessages({ validateCrcs: true })) {
  const topic = indexed.channelsById.get(message.channelId).topic;
  viaIndex[topic] = (viaIndex[topic] ?? 0) + 1;
}

const channelList = [...channels.values()].map((c) => ({
  topic: c.topic,
  messageEncoding: c.messageEncoding,
  schemaName: schemas.get(c.schemaId)?.name ?? "",
  schemaEncoding: schemas.get(c.schemaId)?.encoding ?? "",
}));
console.log(
  JSON.stringify({
    library: indexed.header.library,
    chunks: indexed.chunkIndexes.length,
    dataSectionCrc: dataEnd,
    channels: channelList,
    streamed,
    viaIndex,
    metadata,
  }),
);
