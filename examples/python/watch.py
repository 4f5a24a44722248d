#!/usr/bin/env python3
"""A live terminal view of a running Shoal simulation: per vehicle its position, speed over
ground, commanded force and formation error, and the run's tick rate.

    pip install ./python                     # or PYTHONPATH=python from a checkout
    python3 examples/python/watch.py [RUN_ID] [--interval S] [--shoal PATH]

It reads the plant's `records` with a `shoal.Tap` (every vehicle's state and command each tick)
and shows the newest one every `--interval` seconds:

    run 3fa2c0d1 (paper, max)   t 61.20 s   tick 6120/10000   1843 ticks/s
     id  name    kind        x        y      z   speed   |tau|   error
      1  USV 1   usv     133.4     70.3    0.0    3.61   212.1   0.076
      ...

The formation error is |p_i − (p̂₀(t) + h_i)|, with h_i the vehicle's slot from the run folder's
`scenario.resolved.toml` (needs Python 3.11's `tomllib`, or `tomli`) and p̂₀ the leader's pose
from the leader estimates the channel delivers to one follower (a second tap, on
`deliveries/<id>`), extrapolated to t as the followers do. On a smooth leader path that
estimate is within millimetres of the true leader, so the column matches `err_m` of
`trajectory.csv` to about a millimetre; it shows `-` until a leader broadcast has arrived,
and for every vehicle when the offsets cannot be read. The view only reads: a slow terminal
misses ticks, never holds the run back. It ends with the run (exit 0) or on Ctrl-C.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Dict, List, Optional

from shoal import ShoalError, Tap, attach
from shoal.agent import extrapolate, inertial
from shoal.protocol import LeaderEstimate, VehicleRecord
from shoal.run import Run


def slot_offsets(run: Run) -> Dict[int, List[float]]:
    """Every vehicle's `offset_ned_m` from the run folder's scenario.resolved.toml, or {} when
    it cannot be read (the folder is relative to the orchestrator's working directory)."""
    try:
        import tomllib as toml
    except ImportError:
        try:
            import tomli as toml  # type: ignore[no-redef]
        except ImportError:
            return {}
    folder = run.out_dir
    if not os.path.isabs(folder):
        try:
            folder = os.path.join(os.readlink(f"/proc/{run.pid}/cwd"), folder)
        except OSError:
            return {}
    try:
        with open(os.path.join(folder, "scenario.resolved.toml"), "rb") as f:
            scenario = toml.load(f)
    except (OSError, ValueError):
        return {}
    return {int(v["id"]): [float(x) for x in v.get("offset_ned_m", [0, 0, 0])]
            for v in scenario.get("vehicle", [])}


def leader_tap(run: Run, offsets: Dict[int, List[float]]) -> Optional[Tap]:
    """A tap on the deliveries of the first closed-loop follower (the only ones that have a
    `deliveries/<id>` service), or None."""
    for vid in sorted(offsets):
        try:
            return Tap(run, f"deliveries/{vid}")
        except ShoalError:
            continue
    return None


def row(rec: VehicleRecord, name: str, kind: str, error: Optional[float]) -> str:
    eta, eta_dot = inertial(rec.state)
    speed = math.sqrt(sum(v * v for v in eta_dot[:3]))
    tau = math.sqrt(sum(rec.tau[i] ** 2 for i in range(rec.state.dof)))
    err = f"{error:7.3f}" if error is not None else "      -"
    return (f"{rec.state.id:3d}  {name:<8.8} {kind:<4} {eta[0]:8.1f} {eta[1]:8.1f} "
            f"{eta[2]:6.1f} {speed:7.2f} {tau:8.1f} {err}")


def main() -> int:
    ap = argparse.ArgumentParser(description="A live view of a running Shoal simulation.")
    ap.add_argument("run_id", nargs="?", help="the run to watch (default: the only one running)")
    ap.add_argument("--interval", type=float, default=0.5, help="refresh period, s")
    ap.add_argument("--shoal", default=None, help="find the run with `PATH ps --json`")
    args = ap.parse_args()
    try:
        if not args.interval > 0:
            raise ShoalError("--interval must be positive")
        run = attach(args.run_id, args.shoal)
        offsets = slot_offsets(run)
        records = Tap(run, "records")
        deliveries = leader_tap(run, offsets)
    except ShoalError as e:
        print(f"error: {e}", file=sys.stderr)
        return e.code
    names = {v.id: (v.name, v.kind) for v in run.vehicles}
    clear = "\x1b[H\x1b[2J" if sys.stdout.isatty() else ""
    leader: Optional[LeaderEstimate] = None
    newest = None
    rate_tick, rate_wall, rate = None, time.monotonic(), 0.0
    try:
        next_view = time.monotonic() + args.interval
        while run.alive():
            # `deliveries` keeps only its newest two messages for a tap (most are empty): look
            # often, or the leader's broadcasts go by unseen.
            time.sleep(0.001)
            while deliveries is not None and (msg := deliveries.poll()) is not None:
                for d in msg.items:
                    est = d.sample.leader
                    if est.valid and (leader is None or est.t_origin > leader.t_origin):
                        leader = LeaderEstimate.from_buffer_copy(est)
            while (msg := records.poll()) is not None:
                newest = msg
            now = time.monotonic()
            if newest is None or now < next_view:
                continue
            next_view = now + args.interval
            if rate_tick is not None and now > rate_wall:
                rate = (newest.tick - rate_tick) / (now - rate_wall)
            rate_tick, rate_wall = newest.tick, now
            ref = extrapolate(leader, newest.t) if leader is not None else None
            lines = [f"run {run.run_id} ({run.scenario}, {run.pace})   t {newest.t:.2f} s   "
                     f"tick {newest.tick}/{run.ticks}   {rate:.0f} ticks/s",
                     " id  name     kind        x        y      z   speed    |tau|   error"]
            for rec in newest.items:
                vid = rec.state.id
                error = None
                if ref is not None and vid in offsets:
                    eta, _ = inertial(rec.state)
                    error = math.sqrt(sum((eta[i] - ref.eta[i] - offsets[vid][i]) ** 2
                                          for i in range(3)))
                name, kind = names.get(vid, ("?", "?"))
                lines.append(row(rec, name, kind, error))
            print(clear + "\n".join(lines), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        records.close()
        if deliveries is not None:
            deliveries.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
