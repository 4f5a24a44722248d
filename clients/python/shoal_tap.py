#!/usr/bin/env python3
"""Watch a running Shoal simulation from Python: every vehicle's state, tick by tick.

    python3 clients/python/shoal_tap.py [RUN_ID] [--records] [--precise] [--ticks N] [--every K]
                                        [--shoal PATH]

It finds the run with `shoal ps --json` (the only running one when RUN_ID is left out), checks
the protocol version, opens the run's `states` service through the iceoryx2 Python bindings
(PyPI `iceoryx2` 0.10.0) with `ctypes` mirrors of `VehicleState` and `TickHeader`
(docs/protocol.md §4), and prints one line per state message it sees:

    tick 1200 t 12.00 s | 1 USV x 11.93 y -0.04 z 0.00 psi 0.021 | 2 USV ...

With `--records` it reads the plant's `records` instead (`VehicleRecord`: the state with the
applied command and the agent's telemetry, two grant windows of buffer), and at the end says on
stderr how many ticks it missed. `--precise` prints x and y with every digit (Python's repr: the
shortest text that reads back as the same double).

A tap only reads: `states` keeps the newest two messages for it and overwrites older ones,
`records` drops a new one for a tap whose buffer is full, so a tap that stops reading (or is
slow) misses ticks and never holds the run back. It polls every millisecond; it ends when the
run ends (exit 0), after `--ticks` messages, or on Ctrl-C. One-line errors, exit 2: no such run,
a protocol version it does not speak, no bindings.
"""

import argparse
import ctypes
import json
import os
import shutil
import subprocess
import sys
import time

PROTOCOL_VERSION = 1


class TickHeader(ctypes.Structure):
    """`shoal::TickHeader` (docs/protocol.md §4): 24 bytes."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("compute_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::TickHeader"


class VehicleState(ctypes.Structure):
    """`shoal::VehicleState` (docs/protocol.md §4): 104 bytes, native layout: an AUV (`dof` 6)
    has η = [x, y, z, φ, θ, ψ] in NED (m, rad) and ν = [u, v, w, p, q, r] in the body frame
    (m/s, rad/s); a USV (`dof` 3) η = [x, y, ψ], ν = [u, v, r], the rest 0."""

    _fields_ = [
        ("id", ctypes.c_uint32),
        ("dof", ctypes.c_uint32),
        ("eta", ctypes.c_double * 6),
        ("nu", ctypes.c_double * 6),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::VehicleState"


class AgentTelemetry(ctypes.Structure):
    """`shoal::AgentTelemetry` (docs/protocol.md §4): 144 bytes."""

    _fields_ = [
        ("kind", ctypes.c_uint32),
        ("triggered", ctypes.c_uint32),
        ("sample_seq", ctypes.c_uint64),
        ("sigma", ctypes.c_double),
        ("xi_sq", ctypes.c_double),
        ("s_norm", ctypes.c_double),
        ("w_hat_norm", ctypes.c_double),
        ("lambda_hat", ctypes.c_double * 6),
        ("bhat", ctypes.c_double * 6),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::AgentTelemetry"


class VehicleRecord(ctypes.Structure):
    """`shoal::VehicleRecord` (docs/protocol.md §4): 344 bytes."""

    _fields_ = [
        ("state", VehicleState),
        ("tau", ctypes.c_double * 6),
        ("tau_act", ctypes.c_double * 6),
        ("telemetry", AgentTelemetry),
    ]

    @staticmethod
    def type_name() -> str:
        return "shoal::VehicleRecord"


def fail(msg: str) -> "None":
    print(f"error: {msg}", file=sys.stderr)
    sys.exit(2)


def find_run(shoal: str, run_id: "str | None") -> dict:
    """The run's entry of `shoal ps --json`."""
    try:
        out = subprocess.run([shoal, "ps", "--json"], capture_output=True, text=True, timeout=30)
    except OSError as e:
        fail(f"cannot start {shoal} ({e}); give the binary with --shoal")
    if out.returncode != 0:
        fail(f"`{shoal} ps --json` failed: {out.stderr.strip()}")
    runs = json.loads(out.stdout)["runs"]
    if run_id is None:
        if not runs:
            fail("no simulation is running (start one with `shoal run`)")
        if len(runs) != 1:
            fail(f"{len(runs)} simulations are running; name one (`shoal ps` lists their run ids)")
        return runs[0]
    for r in runs:
        if r["run_id"] == run_id:
            return r
    fail(f"no running simulation has run id {run_id} (`shoal ps` lists them)")


def open_states(run: dict, service: str = "states"):
    """A node of the run's iceoryx2 configuration and a subscriber to its `states` (or, with
    `service="records"`, its `records`)."""
    try:
        import iceoryx2 as iox
    except ImportError:
        fail("the iceoryx2 Python bindings are missing: python3 -m pip install iceoryx2==0.10.0")
    iox.set_log_level(iox.LogLevel.Error)
    cfg = iox.config.default()
    cfg.global_cfg.prefix = iox.FileName.new(run["iceoryx2"]["prefix"])
    cfg.global_cfg.root_path = iox.Path.new(run["iceoryx2"]["root"])
    node = (
        iox.NodeBuilder.new()
        .name(iox.NodeName.new(f"tap-{os.getpid()}"))
        .config(cfg)
        .create(iox.ServiceType.Ipc)
    )
    element = VehicleState if service == "states" else VehicleRecord
    port_factory = (
        node.service_builder(iox.ServiceName.new(service))
        .publish_subscribe(iox.Slice[element])
        .user_header(TickHeader)
        .open()
    )
    return iox, node, port_factory, port_factory.subscriber_builder().create()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_id", nargs="?", help="the run to watch (default: the only one running)")
    ap.add_argument("--ticks", type=int, default=0, help="stop after N state messages (0: never)")
    ap.add_argument("--every", type=int, default=1, help="print every K-th message")
    ap.add_argument("--records", action="store_true", help="read `records`, not `states`")
    ap.add_argument("--precise", action="store_true", help="x and y with every digit")
    ap.add_argument("--shoal", default=os.environ.get("SHOAL") or shutil.which("shoal") or "shoal",
                    help="the shoal binary (default: $SHOAL, then shoal on PATH)")
    args = ap.parse_args()
    if args.every < 1 or args.ticks < 0:
        fail("--every must be at least 1 and --ticks at least 0")

    run = find_run(args.shoal, args.run_id)
    if run["protocol_version"] != PROTOCOL_VERSION:
        fail(f"run {run['run_id']} speaks protocol {run['protocol_version']}, "
             f"this tap speaks {PROTOCOL_VERSION}")
    names = {v["id"]: v for v in run["vehicles"]}
    dt = run["dt_s"]
    try:
        iox, node, _service, sub = open_states(run, "records" if args.records else "states")
    except Exception as e:  # the bindings raise their own error types
        if "ExceedsMaxSupportedSubscribers" in str(e):
            fail(f"every tap place of run {run['run_id']} is taken (`shoal run --taps N` "
                 "sets how many it has)")
        fail(f"cannot open the states of run {run['run_id']}: {e}")

    seen = 0
    first = last = None
    root = run["iceoryx2"]["root"]
    try:
        while args.ticks == 0 or seen < args.ticks:
            sample = sub.receive()
            if sample is None:
                # The run removes its root folder when it ends.
                if not os.path.isdir(root):
                    break
                time.sleep(0.001)
                continue
            tick = sample.user_header().contents.tick
            if first is None:
                first = tick
            last = tick
            states = sample.payload()
            # The sample header counts the elements; the bindings' Slice of a slice published
            # from Rust reports its length in bytes (0.10.0).
            count = sample.header.number_of_elements
            if seen % args.every == 0:
                parts = []
                for i in range(count):
                    s = states[i].state if args.records else states[i]
                    kind = names.get(s.id, {}).get("kind", "?").upper()
                    z = s.eta[2] if s.dof == 6 else 0.0
                    if args.precise:
                        parts.append(f"{s.id} {kind} x {s.eta[0]!r} y {s.eta[1]!r}")
                    else:
                        parts.append(f"{s.id} {kind} x {s.eta[0]:.2f} y {s.eta[1]:.2f} "
                                     f"z {z:.2f} psi {s.eta[s.dof - 1]:.3f}")
                print(f"tick {tick} t {tick * dt:.2f} s | " + " | ".join(parts), flush=True)
            seen += 1
            del sample
    except KeyboardInterrupt:
        return 130
    if args.records and first is not None:
        missed = last - first + 1 - seen
        print(f"tap: {seen} messages, ticks {first}..{last}, {missed} missed", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
