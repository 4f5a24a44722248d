#!/usr/bin/env python3
"""Check a Shoal MCAP recording with the reference Python reader and its protobuf decoder
(`pip install mcap mcap-protobuf-support`).

    python3 mcap_reader.py RECORDING.mcap EXPECTED.json

EXPECTED.json:
    {"vehicles": [0, 1, ...],              # node ids, the leader (0) included
     "messages": {"/vehicle/0/pose": 21, "/events/trigger": 5, ...},   # exact counts per topic
     "exact_topics": true}                 # optional: no topic beyond those listed

A topic expected with 0 messages may be absent (the SDK's writer registers a channel with its
first message). Asserts: the summary section is there (a closed file); exactly one
`/vehicle/<id>/pose` channel per listed vehicle and none for any other id, each
`foxglove.PoseInFrame` in protobuf with a protobuf schema; every listed topic has exactly its
count; the summary statistics agree with the messages actually read; every message of every
channel decodes with its schema, log times go forward per channel, poses carry frame `ned`, a
unit quaternion and a timestamp equal to their log time, states name their vehicle, scene updates
hold every vehicle's shape. Prints one line per topic and a closing `N passed, N failed` line;
exits 1 on any failure.
"""

import json
import math
import re
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

POSE_TOPIC = re.compile(r"^/vehicle/(\d+)/pose$")
STATE_TOPIC = re.compile(r"^/vehicle/(\d+)/state$")


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    path, expected_path = sys.argv[1], sys.argv[2]
    with open(expected_path, encoding="utf-8") as f:
        expected = json.load(f)
    vehicles = sorted(int(v) for v in expected.get("vehicles", []))
    want = {str(k): int(v) for k, v in expected.get("messages", {}).items()}
    exact = bool(expected.get("exact_topics", False))

    failures = []
    checks = 0

    def check(ok: bool, what: str) -> None:
        nonlocal checks
        checks += 1
        if not ok:
            failures.append(what)

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        check(summary is not None, f"{path}: no summary section")
        if summary is None:
            return report(checks, failures)
        channels = summary.channels
        schemas = summary.schemas

        # One pose channel per vehicle, the leader included.
        pose_ids = {}
        for ch in channels.values():
            m = POSE_TOPIC.match(ch.topic)
            if m:
                pose_ids.setdefault(int(m.group(1)), []).append(ch)
        check(
            sorted(pose_ids) == vehicles,
            f"pose channels for ids {sorted(pose_ids)}, expected {vehicles}",
        )
        for vid, chans in pose_ids.items():
            check(len(chans) == 1, f"vehicle {vid}: {len(chans)} pose channels")
            for ch in chans:
                schema = schemas.get(ch.schema_id)
                check(
                    schema is not None and schema.name == "foxglove.PoseInFrame",
                    f"{ch.topic}: schema {getattr(schema, 'name', None)}",
                )
                check(
                    schema is not None and schema.encoding == "protobuf",
                    f"{ch.topic}: schema encoding {getattr(schema, 'encoding', None)}",
                )
                check(ch.message_encoding == "protobuf", f"{ch.topic}: {ch.message_encoding}")

        topics = {ch.topic for ch in channels.values()}
        for topic, n in want.items():
            check(n == 0 or topic in topics, f"{topic}: no such channel")
        if exact:
            extra = sorted(topics - set(want))
            check(not extra, f"unexpected topics {extra}")

        # Decode every message of every channel: counts, time order, content.
        seen = {}
        last_time = {}
        bad = {}

        def fail_once(topic: str, what: str) -> None:
            # One failure line per topic and kind of problem, not one per message.
            if (topic, what.split(":")[0]) not in bad:
                bad[(topic, what.split(":")[0])] = True
                check(False, f"{topic}: {what}")

        for schema, channel, message, decoded in reader.iter_decoded_messages(
            log_time_order=False
        ):
            topic = channel.topic
            seen[topic] = seen.get(topic, 0) + 1
            prev = last_time.get(channel.id, 0)
            if message.log_time < prev:
                fail_once(topic, f"log_time {message.log_time} < {prev}")
            last_time[channel.id] = message.log_time
            if POSE_TOPIC.match(topic):
                q = decoded.pose.orientation
                norm = math.sqrt(q.x**2 + q.y**2 + q.z**2 + q.w**2)
                if decoded.frame_id != "ned" or abs(norm - 1.0) > 1e-9:
                    fail_once(topic, f"bad pose: {decoded}")
                stamp = decoded.timestamp.seconds * 1_000_000_000 + decoded.timestamp.nanos
                if stamp != message.log_time:
                    fail_once(topic, f"timestamp: {stamp} != log_time {message.log_time}")
            elif STATE_TOPIC.match(topic):
                vid = int(STATE_TOPIC.match(topic).group(1))
                if decoded.id != vid or not math.isclose(
                    decoded.t * 1e9, message.log_time, abs_tol=1.0
                ):
                    fail_once(topic, f"state: id {decoded.id}, t {decoded.t}")
            elif topic == "/tf":
                children = [t.child_frame_id for t in decoded.transforms]
                want_children = ["ned"] + [f"vehicle_{v}" for v in vehicles]
                if children != want_children:
                    fail_once(topic, f"frames: {children}")
            elif topic == "/scene":
                ids = {e.id for e in decoded.entities}
                missing = {f"vehicle/{v}" for v in vehicles} - ids
                if missing or "slots" not in ids or "links" not in ids:
                    fail_once(topic, f"entities: {sorted(ids)}")
            elif topic.startswith("/events/"):
                if not decoded.kind:
                    fail_once(topic, f"event without kind: {decoded}")

        stats = summary.statistics
        by_id = stats.channel_message_counts if stats is not None else {}
        for cid, ch in channels.items():
            n = seen.get(ch.topic, 0)
            check(by_id.get(cid, 0) == n, f"{ch.topic}: statistics say {by_id.get(cid, 0)}, read {n}")
        for topic, n in sorted(want.items()):
            got = seen.get(topic, 0)
            print(f"{topic}: {got} messages decoded (expected {n})")
            check(got == n, f"{topic}: {got} messages, expected {n}")
    return report(checks, failures)


def report(checks: int, failures: list) -> int:
    for f in failures:
        print(f"FAIL {f}")
    print(f"mcap_reader: {checks - len(failures)} passed, {len(failures)} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
