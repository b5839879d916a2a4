"""Reads a pipesnake log with the official MCAP reader (PyPI `mcap`) and prints what it found as
JSON: per-topic message counts from the summary (or from a linear scan for a torn file), schema
names and encodings, attachment names, metadata names. Used by tests/stack.rs."""
import json
import sys

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message, Schema, Attachment, Metadata

path = sys.argv[1]
out = {"topics": {}, "schemas": {}, "attachments": [], "metadata": [], "torn": None}
channels, schemas = {}, {}
with open(path, "rb") as f:
    try:
        # A linear scan that works with or without a summary section (a killed logger's file).
        for rec in StreamReader(f, skip_magic=False).records:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
                s = schemas[rec.schema_id]
                out["schemas"][rec.topic] = [s.name, s.encoding, rec.message_encoding]
            elif isinstance(rec, Message):
                topic = channels[rec.channel_id].topic
                if channels[rec.channel_id].message_encoding == "json":
                    json.loads(rec.data)  # every message of a JSON channel is JSON
                out["topics"][topic] = out["topics"].get(topic, 0) + 1
            elif isinstance(rec, Attachment):
                out["attachments"].append(rec.name)
            elif isinstance(rec, Metadata):
                out["metadata"].append(rec.name)
    except (McapError, EOFError, ValueError, KeyError) as e:
        out["torn"] = f"{type(e).__name__}: {e}"
if out["torn"] is None:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        out["summary_counts"] = {
            c.topic: summary.statistics.channel_message_counts.get(c.id, 0)
            for c in summary.channels.values()
        }
print(json.dumps(out))
