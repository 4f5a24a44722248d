"""Taps: read a running simulation from outside, tick by tick (docs/protocol.md §7).

    from shoal import attach, Tap
    with Tap(attach(), "records") as tap:
        for msg in tap:                       # until the run ends
            print(msg.tick, msg.items[0].state.eta[0])
            if msg.array is not None:         # with numpy: a structured array over the copies
                print(msg.array["state"]["eta"][:, :2])
    print(tap.missed, "ticks missed")

A tap only reads and never holds the run back: `states` keeps the newest two messages for it
and overwrites older ones, `records` (two grant windows of buffer) drops a new one for a tap
whose buffer is full. So a slow tap misses ticks; `Tap.missed` counts them from the
`TickHeader.tick` of what it read. Every message is copied out of shared memory before it is
handed over, so nothing a caller keeps pins the run's memory.

As a command, `python3 -m shoal.tap [RUN_ID] [--records] [--precise] [--ticks N] [--every K]
[--shoal PATH]` prints one line per message:

    tick 1200 t 12.00 s | 1 USV x 11.93 y -0.04 z 0.00 psi 0.021 | 2 USV ...

and, with `--records`, says at the end on stderr how many ticks it missed. It ends when the run
ends (exit 0), after `--ticks` messages, or on Ctrl-C (130). One-line errors, exit 2.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Iterator, List, Optional

from . import protocol as p
from .run import Run, ShoalError, attach, bindings, iox_errors

try:
    import numpy as _np
except ImportError:  # numpy is optional
    _np = None

#: What a tap may read, and each service's element type.
SERVICES = {
    "states": p.VehicleState,
    "records": p.VehicleRecord,
    "channel-events": p.Event,
}


def element_type(service: str) -> type:
    """The slice element of `service` (`deliveries/<id>` carries `Delivery`)."""
    if service.startswith("deliveries/"):
        return p.Delivery
    try:
        return SERVICES[service]
    except KeyError:
        raise ShoalError(
            f"a tap reads states, records, channel-events or deliveries/<id>, not {service!r}"
        ) from None


@dataclass
class TickMessage:
    """One message of a tap: its tick, copies of its elements, and (with numpy) a structured
    array over the same copies (fields as the ctypes mirror names them)."""

    tick: int
    #: t_k = k·dt, s.
    t: float
    #: Copies of the elements (`VehicleState`, `VehicleRecord`, `Event` or `Delivery`).
    items: List[Any]
    #: `numpy.ctypeslib.as_array` of the copies, or None without numpy.
    array: Any = None


def copy_slice(sample: Any, element: type) -> ctypes.Array:
    """A copy of a received slice sample's elements. The sample header counts them: the
    bindings' Slice of a slice published from Rust reports its length in bytes (0.10.0)."""
    n = sample.header.number_of_elements
    out = (element * n)()
    if n:
        ctypes.memmove(out, sample.payload().data_ptr, n * ctypes.sizeof(element))
    return out


class Tap:
    """A subscriber on one of a run's tap services (`states`, `records`, `channel-events`,
    `deliveries/<id>`), opened with the payload and header types of docs/protocol.md §4."""

    def __init__(self, run: Run, service: str = "states", name: Optional[str] = None) -> None:
        self.run = run
        self.service = service
        self.element = element_type(service)
        iox = bindings()
        self._node = run.node(name or f"tap-{os.getpid()}-{id(self) & 0xFFFF:x}")
        try:
            self._factory = (
                self._node.service_builder(iox.ServiceName.new(service))
                .publish_subscribe(iox.Slice[self.element])
                .user_header(p.TickHeader)
                .open()
            )
            buffer = self._factory.static_config.subscriber_max_buffer_size
            self._sub = self._factory.subscriber_builder().buffer_size(buffer).create()
        except iox_errors() as e:
            if "ExceedsMaxSupportedSubscribers" in repr(e) or "ExceedsMaxNumberOfNodes" in repr(e):
                raise ShoalError(
                    f"every tap place of run {run.run_id} is taken (`shoal run --taps N` "
                    "sets how many it has)"
                ) from e
            raise ShoalError(f"cannot open {service} of run {run.run_id}: {e!r}") from e
        #: Messages read so far.
        self.seen = 0
        #: Tick of the first and the last message read.
        self.first: Optional[int] = None
        self.last: Optional[int] = None
        #: Ticks between the first and the last message that it never read.
        self.missed = 0

    def poll(self) -> Optional[TickMessage]:
        """The next message if one is there (never blocks)."""
        sample = self._sub.receive()
        if sample is None:
            return None
        tick = sample.user_header().contents.tick
        items = copy_slice(sample, self.element)
        del sample  # hand the shared memory back at once
        if self.last is not None and tick > self.last + 1:
            self.missed += tick - self.last - 1
        if self.first is None:
            self.first = tick
        self.last = tick
        self.seen += 1
        array = _np.ctypeslib.as_array(items) if _np is not None and len(items) else None
        return TickMessage(tick, tick * self.run.dt, list(items), array)

    def __iter__(self) -> Iterator[TickMessage]:
        """Every message until the run ends, polling every millisecond."""
        idle = 0
        while True:
            msg = self.poll()
            if msg is not None:
                idle = 0
                yield msg
                continue
            idle += 1
            # The run removes its root folder when it ends; looking every 0.1 s is plenty.
            if idle % 100 == 0 and not self.run.alive():
                return
            time.sleep(0.001)

    def close(self) -> None:
        """Drop the subscriber and the node (the run then has the tap place free again)."""
        for attr in ("_sub", "_factory", "_node"):
            obj = getattr(self, attr, None)
            delete = getattr(obj, "delete", None)
            if delete is not None:  # ports have one; a factory or node goes with its reference
                delete()
            setattr(self, attr, None)

    def __enter__(self) -> "Tap":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _line(msg: TickMessage, kinds: dict, records: bool, precise: bool) -> str:
    parts = []
    for item in msg.items:
        s = item.state if records else item
        kind = kinds.get(s.id, "?").upper()
        if precise:
            parts.append(f"{s.id} {kind} x {s.eta[0]!r} y {s.eta[1]!r}")
        else:
            z = s.eta[2] if s.dof == 6 else 0.0
            parts.append(
                f"{s.id} {kind} x {s.eta[0]:.2f} y {s.eta[1]:.2f} z {z:.2f} "
                f"psi {s.eta[s.dof - 1]:.3f}"
            )
    return f"tick {msg.tick} t {msg.t:.2f} s | " + " | ".join(parts)


def print_messages(tap, kinds_of, records: bool, precise: bool, ticks: int = 0, every: int = 1,
                   summary: bool = True) -> int:
    """Print every `every`-th message of `tap` (a `Tap` or a `ZenohTap`) as one line, stopping
    after `ticks` messages (0: never); `kinds_of(msg)` gives the message's `{id: kind}`. With
    `summary`, a last line on stderr says what was read. Returns the exit code (130 on Ctrl-C)."""
    try:
        for msg in tap:
            if (tap.seen - 1) % every == 0:
                print(_line(msg, kinds_of(msg), records, precise), flush=True)
            if ticks and tap.seen >= ticks:
                break
    except KeyboardInterrupt:
        return 130
    if summary and tap.first is not None:
        print(f"tap: {tap.seen} messages, ticks {tap.first}..{tap.last}, "
              f"{tap.missed} missed", file=sys.stderr)
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    """`python3 -m shoal.tap`: print every vehicle's state, tick by tick."""
    ap = argparse.ArgumentParser(
        prog="python3 -m shoal.tap", description="Print a running Shoal simulation's states."
    )
    ap.add_argument("run_id", nargs="?", help="the run to watch (default: the only one running)")
    ap.add_argument("--ticks", type=int, default=0, help="stop after N messages (0: never)")
    ap.add_argument("--every", type=int, default=1, help="print every K-th message")
    ap.add_argument("--records", action="store_true", help="read `records`, not `states`")
    ap.add_argument("--precise", action="store_true", help="x and y with every digit")
    ap.add_argument("--shoal", default=None,
                    help="find the run with `PATH ps --json` instead of the run registry")
    args = ap.parse_args(argv)
    try:
        if args.every < 1 or args.ticks < 0:
            raise ShoalError("--every must be at least 1 and --ticks at least 0")
        run = attach(args.run_id, args.shoal)
        kinds = {v.id: v.kind for v in run.vehicles}
        with Tap(run, "records" if args.records else "states") as tap:
            return print_messages(tap, lambda _msg: kinds, args.records, args.precise,
                                  args.ticks, args.every, summary=args.records)
    except ShoalError as e:
        print(f"error: {e}", file=sys.stderr)
        return e.code


if __name__ == "__main__":
    sys.exit(main())
