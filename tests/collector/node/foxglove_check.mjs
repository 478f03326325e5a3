// Opens an MCAP as Foxglove does: each channel parsed by Foxglove's channel rules (its
// open-source mcap-support: parseChannel, parseJsonSchema, parseProtobufSchema, restated here),
// then every message decoded with that channel's deserializer. Prints one JSON document.
//   node foxglove_check.mjs FILE.mcap
//
// JSON channels (message encoding "json", schema encoding "jsonschema"): the root schema and
// every nested object schema must say "type": "object" and have "properties"; each property
// has exactly one "type" of boolean, string (no contentEncoding but base64), number, integer,
// object (the same rules, recursively) or array (whose "items" have one of those types; strings
// without a contentEncoding), or a oneOf whose alternatives all have a numeric "const". Anything
// else (a type list such as ["integer", "null"], "null", no type) drops the channel. Messages
// decode with JSON.parse, so every number in the bytes is also compared with the decoded value:
// an integer literal beyond 2^53 that JavaScript rounds is counted in "inexact".
// Protobuf channels (message encoding "protobuf", schema encoding "protobuf"): the schema is a
// FileDescriptorSet, loaded by protobufjs (Root.fromDescriptor, resolveAll), the type looked up
// by the schema name; messages decode with toObject({defaults: true}), google.protobuf.Timestamp
// and Duration as {sec, nsec} (seconds beyond 2^53 - 1 refused).
import { readFile } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { decompress } from "fzstd";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";

const decompressHandlers = {
  zstd: (buffer, size) => decompress(buffer, new Uint8Array(Number(size))),
};

function checkJsonSchema(schema, typeName, keyPath, datatypes) {
  if (schema.type !== "object") {
    throw new Error(`Expected "type": "object" for schema ${typeName}, got ${JSON.stringify(schema.type)}`);
  }
  if (schema.properties === null || typeof schema.properties !== "object") {
    throw new Error(`schema ${typeName} has no "properties"`);
  }
  const fields = [];
  for (const [name, field] of Object.entries(schema.properties)) {
    const path = [...keyPath, name].join(".");
    if (Array.isArray(field.oneOf)) {
      if (!field.oneOf.every((alternative) => typeof alternative.const === "number")) {
        throw new Error(`Unsupported type for ${path}: oneOf alternatives must have number values`);
      }
      fields.push({ name, type: "uint32" });
      continue;
    }
    switch (field.type) {
      case "boolean":
        fields.push({ name, type: "bool" });
        break;
      case "string":
        if (field.contentEncoding !== undefined && field.contentEncoding !== "base64") {
          throw new Error(`Unsupported contentEncoding ${JSON.stringify(field.contentEncoding)} in ${path}`);
        }
        fields.push({ name, type: field.contentEncoding === "base64" ? "uint8[]" : "string" });
        break;
      case "number":
        fields.push({ name, type: "float64" });
        break;
      case "integer":
        fields.push({ name, type: "uint32" });
        break;
      case "object":
        checkJsonSchema(field, `${typeName}.${name}`, [...keyPath, name], datatypes);
        fields.push({ name, type: `${typeName}.${name}` });
        break;
      case "array": {
        const items = field.items ?? {};
        if (items.type === "object") {
          checkJsonSchema(items, `${typeName}.${name}`, [...keyPath, name], datatypes);
        } else if (!["boolean", "string", "number", "integer"].includes(items.type)) {
          throw new Error(`Unsupported type ${JSON.stringify(items.type)} for array item ${path}`);
        } else if (items.type === "string" && items.contentEncoding !== undefined) {
          throw new Error(`Unsupported contentEncoding for array item ${path}`);
        }
        fields.push({ name, type: `${items.type}[]` });
        break;
      }
      default:
        throw new Error(`Unsupported type ${JSON.stringify(field.type)} for ${path}`);
    }
  }
  datatypes[typeName] = fields;
}

// Number literals of a JSON text, in order (outside strings).
function numberLiterals(text) {
  const out = [];
  const pattern = /-?\d+(?:\.\d+)?(?:[eE][+-]?\d+)?/y;
  for (let i = 0; i < text.length; ) {
    const c = text[i];
    if (c === '"') {
      for (i++; text[i] !== '"'; i++) if (text[i] === "\\") i++;
      i++;
    } else if (c === "-" || (c >= "0" && c <= "9")) {
      pattern.lastIndex = i;
      const match = pattern.exec(text);
      out.push(match[0]);
      i += match[0].length;
    } else i++;
  }
  return out;
}

function numberLeaves(value, out = []) {
  if (typeof value === "number") out.push(value);
  else if (Array.isArray(value)) value.forEach((v) => numberLeaves(v, out));
  else if (value !== null && typeof value === "object") Object.values(value).forEach((v) => numberLeaves(v, out));
  return out;
}

// The literals whose decoded number is not the value the bytes hold.
function inexactNumbers(text, decoded) {
  const literals = numberLiterals(text);
  const leaves = numberLeaves(decoded);
  if (literals.length !== leaves.length) return [`${literals.length} literals, ${leaves.length} numbers`];
  const inexact = [];
  literals.forEach((literal, i) => {
    const integer = /^-?\d+$/.test(literal);
    const exact = integer ? Number.isInteger(leaves[i]) && BigInt(literal) === BigInt(leaves[i]) : Number(literal) === leaves[i];
    if (!exact) inexact.push(`${literal} -> ${leaves[i]}`);
  });
  return inexact;
}

function jsonChannel(channel, schema) {
  const decoder = new TextDecoder();
  if (schema !== undefined && schema.encoding !== "jsonschema") {
    throw new Error(`Message encoding json with schema encoding '${schema.encoding}' is not supported`);
  }
  const datatypes = {};
  if (schema !== undefined && schema.data.length > 0) {
    const parsed = JSON.parse(decoder.decode(schema.data));
    if (typeof parsed !== "object") throw new Error(`Invalid schema, expected JSON object, got ${typeof parsed}`);
    checkJsonSchema(parsed, schema.name, [], datatypes);
  }
  return {
    datatypes,
    deserialize: (data) => {
      const text = decoder.decode(data);
      const value = JSON.parse(text);
      return { value, inexact: inexactNumbers(text, value) };
    },
  };
}

function asTime(type) {
  if (!type || !(type instanceof protobuf.Type)) return;
  type.setup();
  const toObject = type.toObject;
  type.toObject = (message, options) => {
    const result = toObject.call(type, message, options);
    const seconds = BigInt(String(result.seconds ?? 0));
    if (seconds > BigInt(Number.MAX_SAFE_INTEGER)) {
      throw new Error(`Timestamps with seconds greater than 2^53-1 are not supported (seconds=${seconds})`);
    }
    return { sec: Number(seconds), nsec: result.nanos ?? 0 };
  };
}

function protobufChannel(channel, schema) {
  if (schema?.encoding !== "protobuf") {
    throw new Error(`Message encoding protobuf with schema encoding '${schema?.encoding}' is not supported (expected protobuf)`);
  }
  const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
  root.resolveAll();
  const type = root.lookupType(schema.name);
  if (type.fullName.replace(/^\./, "") !== schema.name) {
    throw new Error(`Protobuf schema does not contain an entry for '${schema.name}'`);
  }
  asTime(root.lookup(".google.protobuf.Timestamp"));
  asTime(root.lookup(".google.protobuf.Duration"));
  return {
    datatypes: { [schema.name]: type.fieldsArray.map((f) => ({ name: f.name, type: f.type })) },
    deserialize: (data) => {
      const value = type.toObject(type.decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength)), { defaults: true });
      return { value, inexact: [] };
    },
  };
}

function parseChannel(channel, schema) {
  if (channel.messageEncoding === "json") return jsonChannel(channel, schema);
  if (channel.messageEncoding === "protobuf") return protobufChannel(channel, schema);
  throw new Error(`Unsupported encoding ${channel.messageEncoding}`);
}

const bytes = new Uint8Array(await readFile(process.argv[2]));
const readable = {
  size: async () => BigInt(bytes.length),
  read: async (offset, size) => bytes.subarray(Number(offset), Number(offset + size)),
};
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const topics = {};
const parsers = new Map();
for (const channel of reader.channelsById.values()) {
  const schema = reader.schemasById.get(channel.schemaId);
  const entry = { schemaName: schema?.name ?? "", parsed: false, error: null, decoded: 0, failed: 0, inexact: [], fields: null };
  topics[channel.topic] = entry;
  try {
    const parsed = parseChannel(channel, schema);
    parsers.set(channel.id, parsed);
    entry.parsed = true;
    entry.fields = parsed.datatypes[schema?.name ?? ""]?.map((f) => f.name) ?? null;
  } catch (error) {
    entry.error = String(error.message ?? error);
  }
}
for await (const message of reader.readMessages({ validateCrcs: true })) {
  const channel = reader.channelsById.get(message.channelId);
  const entry = topics[channel.topic];
  const parser = parsers.get(message.channelId);
  if (parser === undefined) continue;
  try {
    const { inexact } = parser.deserialize(message.data);
    entry.decoded += 1;
    if (inexact.length && entry.inexact.length < 5) entry.inexact.push(...inexact.slice(0, 5 - entry.inexact.length));
    entry.inexactMessages = (entry.inexactMessages ?? 0) + (inexact.length ? 1 : 0);
  } catch (error) {
    entry.failed += 1;
    entry.error ??= String(error.message ?? error);
  }
}
console.log(JSON.stringify({ topics }));
