#!/usr/bin/env python3
"""Check a Shoal MCAP recording with the reference Python reader (`pip install mcap`).

    python3 mcap_reader.py RECORDING.mcap EXPECTED.json

EXPECTED.json:
    {"vehicles": [0, 1, ...],              # node ids, the leader (0) included
     "messages": {"/vehicle/0/pose": 21, "/events/trigger": 5, ...},   # exact counts per topic
     "exact_topics": true}                 # optional: no topic beyond those listed

Asserts: exactly one `/vehicle/<id>/pose` channel per listed vehicle and none for any other id,
each `foxglove.PoseInFrame` in JSON with a JSON schema; every listed topic has exactly its count;
the summary statistics agree with the messages actually read; every message is JSON, log times go
forward per channel, and poses carry frame `ned` and a unit quaternion. Prints one line per topic
and a closing `N passed, N failed` line; exits 1 on any failure.
"""

import json
import math
import re
import sys

from mcap.reader import make_reader

POSE_TOPIC = re.compile(r"^/vehicle/(\d+)/pose$")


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
        reader = make_reader(f)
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
                    schema is not None and schema.encoding == "jsonschema",
                    f"{ch.topic}: schema encoding {getattr(schema, 'encoding', None)}",
                )
                check(ch.message_encoding == "json", f"{ch.topic}: {ch.message_encoding}")

        topics = {ch.topic for ch in channels.values()}
        for topic in want:
            check(topic in topics, f"{topic}: no such channel")
        if exact:
            extra = sorted(topics - set(want))
            check(not extra, f"unexpected topics {extra}")

        # Read every message: counts, JSON, time order, pose sanity.
        seen = {}
        last_time = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            prev = last_time.get(channel.id, 0)
            if message.log_time < prev:
                check(False, f"{channel.topic}: log_time {message.log_time} < {prev}")
            last_time[channel.id] = message.log_time
            try:
                data = json.loads(message.data)
            except ValueError as e:
                check(False, f"{channel.topic}: message is not JSON: {e}")
                continue
            if POSE_TOPIC.match(channel.topic):
                q = data["pose"]["orientation"]
                norm = math.sqrt(sum(q[k] ** 2 for k in "xyzw"))
                if data.get("frame_id") != "ned" or abs(norm - 1.0) > 1e-9:
                    check(False, f"{channel.topic}: bad pose {data}")
                stamp = data["timestamp"]["sec"] * 1_000_000_000 + data["timestamp"]["nsec"]
                if stamp != message.log_time:
                    check(False, f"{channel.topic}: timestamp {stamp} != log_time {message.log_time}")

        stats = summary.statistics
        by_id = stats.channel_message_counts if stats is not None else {}
        for cid, ch in channels.items():
            n = seen.get(ch.topic, 0)
            check(by_id.get(cid, 0) == n, f"{ch.topic}: statistics say {by_id.get(cid, 0)}, read {n}")
        for topic, n in sorted(want.items()):
            got = seen.get(topic, 0)
            print(f"{topic}: {got} messages (expected {n})")
            check(got == n, f"{topic}: {got} messages, expected {n}")
    return report(checks, failures)


def report(checks: int, failures: list) -> int:
    for f in failures:
        print(f"FAIL {f}")
    print(f"mcap_reader: {checks - len(failures)} passed, {len(failures)} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
