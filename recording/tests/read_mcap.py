#!/usr/bin/env python3
"""Independent reader of a swarm recording.mcap (PyPI `mcap` and
`mcap-protobuf-support`, nothing from the swarm code base).

    python3 read_mcap.py FILE.mcap > report.json

Prints one JSON object: header, channels (topic, schema name and encoding,
message encoding, message count, count from the summary statistics),
metadata records, the decoded true poses of /tf and the poses of
/agent/*/estimate per message, the /events log lines, the /camera image headers with a byte sum,
and the decoded JSON of /links and /agent/*/status.

Exit status 3 means the Python packages are missing (the message says how to
install them); 1 means the file could not be read.
"""

import json
import math
import sys

try:
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader
    from mcap_protobuf.decoder import DecoderFactory
except ImportError as e:
    sys.stderr.write(
        f"read_mcap.py: missing Python package ({e}); install them with\n"
        "    python3 -m pip install -r recording/tests/requirements.txt\n"
    )
    sys.exit(3)


def pose(p):
    q = p.orientation
    return {
        "x": p.position.x,
        "y": p.position.y,
        "z": p.position.z,
        "qx": q.x,
        "qy": q.y,
        "qz": q.z,
        "qw": q.w,
        "yaw": 2.0 * math.atan2(q.z, q.w),
    }


def transform(t):
    q = t.rotation
    return {
        "timestamp": stamp_ns(t.timestamp),
        "parent_frame_id": t.parent_frame_id,
        "child_frame_id": t.child_frame_id,
        "x": t.translation.x,
        "y": t.translation.y,
        "z": t.translation.z,
        "qx": q.x,
        "qy": q.y,
        "qz": q.z,
        "qw": q.w,
        "yaw": 2.0 * math.atan2(q.z, q.w),
    }


def stamp_ns(t):
    return t.seconds * 1_000_000_000 + t.nanos


def main(path):
    # One linear pass with CRC validation of every chunk and the data section.
    with open(path, "rb") as f:
        record_kinds = {}
        for record in StreamReader(f, validate_crcs=True).records:
            kind = type(record).__name__
            record_kinds[kind] = record_kinds.get(kind, 0) + 1

    report = {"records": record_kinds}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        report["header"] = {"profile": header.profile, "library": header.library}
        summary = reader.get_summary()
        stats = summary.statistics if summary else None
        report["metadata"] = {m.name: dict(m.metadata) for m in reader.iter_metadata()}

        channels = {}
        truth, estimates, events, camera, links, status = [], {}, [], [], [], {}
        # Raw pass: count every channel; decode protobuf and JSON ourselves so
        # a channel with an encoding we do not know is still counted.
        factory = DecoderFactory()
        decoders = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            c = channels.setdefault(
                channel.topic,
                {
                    "topic": channel.topic,
                    "schema_name": schema.name if schema else None,
                    "schema_encoding": schema.encoding if schema else None,
                    "message_encoding": channel.message_encoding,
                    "message_count": 0,
                    "summary_message_count": (
                        stats.channel_message_counts.get(channel.id) if stats else None
                    ),
                    "log_times": [],
                },
            )
            c["message_count"] += 1
            c["log_times"].append(message.log_time)
            if channel.message_encoding == "protobuf":
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for("protobuf", schema)
                msg = decoders[channel.id](message.data)
            elif channel.message_encoding == "json":
                msg = json.loads(message.data)
            else:
                continue
            topic = channel.topic
            entry = {"log_time": message.log_time, "publish_time": message.publish_time}
            if topic == "/tf":
                entry["transforms"] = [transform(t) for t in msg.transforms]
                truth.append(entry)
            elif topic.startswith("/agent/") and topic.endswith("/estimate"):
                entry["frame_id"] = msg.frame_id
                entry["pose"] = pose(msg.pose)
                estimates.setdefault(topic, []).append(entry)
            elif topic.startswith("/agent/") and topic.endswith("/status"):
                entry["status"] = msg
                status.setdefault(topic, []).append(entry)
            elif topic == "/events":
                entry["level"] = msg.level
                entry["message"] = msg.message
                entry["name"] = msg.name
                events.append(entry)
            elif topic == "/camera":
                entry["timestamp"] = stamp_ns(msg.timestamp)
                entry["width"] = msg.width
                entry["height"] = msg.height
                entry["step"] = msg.step
                entry["encoding"] = msg.encoding
                entry["data_len"] = len(msg.data)
                entry["data_sum"] = sum(msg.data)
                camera.append(entry)
            elif topic == "/links":
                entry["links"] = msg
                links.append(entry)

    report["statistics"] = (
        {
            "message_count": stats.message_count,
            "channel_count": stats.channel_count,
            "chunk_count": stats.chunk_count,
            "message_start_time": stats.message_start_time,
            "message_end_time": stats.message_end_time,
        }
        if stats
        else None
    )
    report["channels"] = sorted(channels.values(), key=lambda c: c["topic"])
    report["truth"] = truth
    report["estimates"] = estimates
    report["status"] = status
    report["events"] = events
    report["camera"] = camera
    report["links"] = links
    json.dump(report, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.stderr.write("usage: read_mcap.py FILE.mcap\n")
        sys.exit(2)
    try:
        main(sys.argv[1])
    except Exception as e:  # report any failure as a clear one-line error
        sys.stderr.write(f"read_mcap.py: {sys.argv[1]}: {type(e).__name__}: {e}\n")
        sys.exit(1)
