"""Reads a tsm-rt recording with PyPI `mcap` (a reader tsm-rt did not write) and prints, as
JSON: the channels with their schemas, the message count per topic, and every message decoded
by topic (JSON; /scene's protobuf `foxglove.SceneUpdate` by hand, scene_pb.py), so the Rust
side can compare them with trace.csv."""
import json
import sys

from mcap.reader import make_reader

from scene_pb import scene_summary


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = []
        for cid, ch in sorted(summary.channels.items()):
            schema = summary.schemas[ch.schema_id]
            if schema.encoding == "jsonschema":
                json.loads(schema.data)  # a JSON Schema document
            channels.append({
                "id": cid,
                "topic": ch.topic,
                "message_encoding": ch.message_encoding,
                "schema": schema.name,
                "schema_encoding": schema.encoding,
            })
        counts = {}
        messages = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "json":
                value = json.loads(message.data)
            elif channel.message_encoding == "protobuf" and schema.name == "foxglove.SceneUpdate":
                value = scene_summary(message.data)
            else:
                raise SystemExit(f"{channel.topic}: no decoder for {channel.message_encoding} {schema.name}")
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            messages.setdefault(channel.topic, []).append(
                {"log_time": message.log_time, "publish_time": message.publish_time, "value": value}
            )
        stats = summary.statistics
        metadata = {}
        for m in reader.iter_metadata():
            metadata[m.name] = dict(m.metadata)
        attachments = [a.name for a in reader.iter_attachments()]
    json.dump({
        "channels": channels,
        "counts": counts,
        "message_count": stats.message_count if stats else None,
        "chunk_count": stats.chunk_count if stats else None,
        "metadata": metadata,
        "attachments": attachments,
        "messages": messages,
    }, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
