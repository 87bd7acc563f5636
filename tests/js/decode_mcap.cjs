// Decodes every message of an MCAP file with the decoders the Foxglove app uses:
// @mcap/core (records, chunks), fzstd (zstd chunks), @foxglove/rosmsg (ros2msg schema text) and
// @foxglove/rosmsg2-serialization (CDR). Prints JSON: messages per topic, errors, and the
// first /visualization/markers and /tf messages as decoded.
// usage: node decode_mcap.cjs FILE.mcap   (NODE_PATH: the folder holding node_modules)
const fs = require('fs');
const { McapStreamReader } = require('@mcap/core');
const { parse } = require('@foxglove/rosmsg');
const { MessageReader } = require('@foxglove/rosmsg2-serialization');
const fzstd = require('fzstd');

const reader = new McapStreamReader({
  decompressHandlers: { zstd: (data, size) => fzstd.decompress(data, new Uint8Array(Number(size))) },
  validateCrcs: true,
});
reader.append(fs.readFileSync(process.argv[2]));
const schemas = new Map(), channels = new Map(), readers = new Map();
const counts = {}, errors = [], first = {};
let minLogTime = null, record;
const plain = (value) => JSON.parse(JSON.stringify(value, (k, v) => (typeof v === 'bigint' ? Number(v) : v)));
while ((record = reader.nextRecord()) !== undefined) {
  if (record.type === 'Schema') schemas.set(record.id, record);
  else if (record.type === 'Channel') channels.set(record.id, record);
  else if (record.type === 'Message') {
    const channel = channels.get(record.channelId);
    const topic = channel.topic;
    try {
      if (!readers.has(channel.schemaId)) {
        const schema = schemas.get(channel.schemaId);
        if (schema.encoding !== 'ros2msg' || channel.messageEncoding !== 'cdr') throw new Error('not ros2msg/cdr');
        readers.set(channel.schemaId, new MessageReader(parse(new TextDecoder().decode(schema.data), { ros2: true })));
      }
      const message = readers.get(channel.schemaId).readMessage(record.data);
      counts[topic] = (counts[topic] || 0) + 1;
      if (!(topic in first)) first[topic] = plain(message);
      if (minLogTime === null || record.logTime < minLogTime) minLogTime = record.logTime;
    } catch (e) {
      errors.push(`${topic}: ${e.message}`);
    }
  }
}
console.log(JSON.stringify({ counts, errors: errors.slice(0, 20), min_log_time_ns: Number(minLogTime),
  first: { markers: first['/visualization/markers'], tf: first['/tf'], tf_static: first['/tf_static'] } }));
