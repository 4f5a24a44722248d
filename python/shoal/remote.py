"""A run opened to the network (`shoal run --listen ENDPOINT`, docs/protocol.md §8), from any
host that reaches the endpoint, over zenoh (PyPI `eclipse-zenoh`): taps, and agents.

    from shoal.remote import ZenohTap
    with ZenohTap("3fa2c0d1", "tcp/10.0.0.5:7447", "tap:<as printed>", "records") as tap:
        for msg in tap:                       # until the run ends
            print(msg.tick, msg.items[0].state.eta[0])

    PdFollower().run("3fa2c0d1", "USV 2", connect="tcp/10.0.0.5:7447",
                     secret="vehicle-2:<as printed>")                       # an Agent, remotely

The run's bridge republishes `states`, `records` and `channel-events` under
`shoal/<run id>/<service>`, each message the bytes of its iceoryx2 message: the `TickHeader`,
then the slice. A remote reader never holds the run back: the bridge drops what the network
cannot take, so a slow reader misses ticks (`missed` counts them). An agent joins with the
`JoinRequest` of §6.2 as the payload of a query on `shoal/<run id>/join` and gets the
`JoinReply`; then every tick's inputs come on `shoal/<run id>/agent/<id>/tick` and it answers
on `…/command` (§8.3).

Nobody gets in without a secret the run printed (`shoal run --listen` draws one for the taps and
one per external vehicle): the taps' user may only subscribe to the tapped services, a
vehicle's user only join as that vehicle and carry its own ticks.

As a command, `python3 -m shoal.remote RUN_ID --connect ENDPOINT --secret tap:… [--records]
[--precise] [--ticks N]` prints the lines `python3 -m shoal.tap` prints and ends when the run ends (exit
0), after `--ticks` messages, or on Ctrl-C (130). One-line errors, exit 2.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import queue
import sys
import time
from typing import Any, Iterator, List, Optional, Union

from . import protocol as p
from .run import ShoalError
from .tap import SERVICES, TickMessage, print_messages

#: How long a connection to the endpoint is retried (a run just started opens its bridge a
#: moment after it prints its id), s.
CONNECT_PATIENCE_S = 10.0
#: How long the join waits for the bridge's answer, s.
JOIN_PATIENCE_S = 40.0
#: After its last tick an agent stays until the run's bridge goes, at most this long, s.
LINGER_S = 10.0
#: How often a wait looks at the bridge's liveliness, s.
POLL_S = 0.02


class TickIn(ctypes.Structure):
    """Bridge → remote agent: tick k's inputs (`processes/src/remote/wire.rs`), followed by
    `deliveries` × `Delivery`."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("has_own", ctypes.c_uint32),
        ("deliveries", ctypes.c_uint32),
        ("own", p.VehicleState),
    ]


def _zenoh() -> Any:
    try:
        import zenoh
    except ImportError as e:
        raise ShoalError("the zenoh client needs the eclipse-zenoh package "
                         "(python3 -m pip install eclipse-zenoh==1.10.2)") from e
    return zenoh


def key(run_id: str, rest: str) -> str:
    """The zenoh key of `rest` in run `run_id`."""
    return f"shoal/{run_id}/{rest}"


def credential(secret: str) -> tuple:
    """(user, password) of a secret as the run prints it (`user:password`)."""
    user, _, password = secret.partition(":")
    if not user or not password:
        raise ShoalError(f"{secret!r} is not a secret of the form user:password "
                         "(the run prints them)")
    return user, password


def open_session(connect: str, secret: str) -> Any:
    """A zenoh client session to `connect` only (no scouting) as the user of `secret`,
    retried for a while."""
    zenoh = _zenoh()
    user, password = credential(secret)
    cfg = zenoh.Config()
    cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
    cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    cfg.insert_json5("mode", json.dumps("client"))
    cfg.insert_json5("connect/endpoints", json.dumps([connect]))
    cfg.insert_json5("connect/exit_on_failure", "true")
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    # The wheel's shared-memory transport would leave segments in /dev/shm of a killed client;
    # a remote client has no memory to share with the run anyway.
    cfg.insert_json5("transport/shared_memory/enabled", "false")
    until = time.monotonic() + CONNECT_PATIENCE_S
    while True:
        try:
            return zenoh.open(cfg)
        except Exception as e:  # zenoh raises its own ZError
            if time.monotonic() > until:
                reason = str(e).split(" at /")[0]
                raise ShoalError(f"no session at {connect} within {CONNECT_PATIENCE_S:.0f} s: "
                                 f"nothing listens there, or it refused the secret ({reason})"
                                 ) from e
            time.sleep(0.5)  # not faster: the bridge logs every session it refuses


class _Inbox:
    """A subscriber whose samples wait in a queue, so that a read can block with a timeout
    (the bindings' own handlers only poll or block for good)."""

    def __init__(self, session: Any, key_expr: str) -> None:
        self._queue: "queue.SimpleQueue[Any]" = queue.SimpleQueue()
        self._sub = session.declare_subscriber(key_expr, self._queue.put)

    def get(self, timeout_s: float) -> Optional[Any]:
        """The next sample, waiting up to `timeout_s` (0: only what is there)."""
        try:
            return self._queue.get(timeout=timeout_s) if timeout_s > 0 else \
                self._queue.get_nowait()
        except queue.Empty:
            return None


class _Liveliness:
    """Whether the run's bridge is still there (its liveliness token)."""

    def __init__(self, session: Any, run_id: str) -> None:
        self._sub = session.liveliness().declare_subscriber(key(run_id, "alive/bridge"),
                                                            history=True)
        self.seen = False
        self.gone = False

    def poll(self) -> bool:
        """True once the bridge has gone."""
        zenoh = _zenoh()
        while True:
            s = self._sub.try_recv()
            if s is None:
                return self.gone
            if s.kind == zenoh.SampleKind.PUT:
                self.seen = True
            elif s.kind == zenoh.SampleKind.DELETE:
                self.gone = True


class ZenohTap:
    """A subscriber on one of a remote run's tapped services (`states`, `records`,
    `channel-events`) through its bridge at `connect`, logged in with the taps' `secret` (the
    run prints it)."""

    def __init__(self, run_id: str, connect: str, secret: str, service: str = "states",
                 dt: float = 0.01) -> None:
        if service not in SERVICES:
            raise ShoalError(f"the bridge carries {', '.join(SERVICES)}, not {service!r}")
        self.run_id = run_id
        self.element = SERVICES[service]
        #: The run's step, for `TickMessage.t` (a message carries only its tick).
        self.dt = dt
        self._session = open_session(connect, secret)
        self._sub = _Inbox(self._session, key(run_id, service))
        self._bridge = _Liveliness(self._session, run_id)
        #: Messages read so far, the first and last tick read, and the ticks in between it
        #: never read.
        self.seen = 0
        self.first: Optional[int] = None
        self.last: Optional[int] = None
        self.missed = 0

    def poll(self, timeout_s: float = POLL_S) -> Optional[TickMessage]:
        """The next message, waiting up to `timeout_s`."""
        sample = self._sub.get(timeout_s)
        if sample is None:
            return None
        data = bytes(sample.payload.to_bytes())
        head_size = ctypes.sizeof(p.TickHeader)
        size = ctypes.sizeof(self.element)
        if len(data) < head_size or (len(data) - head_size) % size:
            raise ShoalError(f"a {len(data)}-byte message is not a TickHeader and a slice "
                             f"of {self.element.__name__}")
        head = p.TickHeader.from_buffer_copy(data[:head_size])
        n = (len(data) - head_size) // size
        items = list((self.element * n).from_buffer_copy(data[head_size:])) if n else []
        tick = head.tick
        if self.last is not None and tick > self.last + 1:
            self.missed += tick - self.last - 1
        if self.first is None:
            self.first = tick
        self.last = tick
        self.seen += 1
        return TickMessage(tick, tick * self.dt, items)

    def __iter__(self) -> Iterator[TickMessage]:
        """Every message until the run's bridge goes (the run ended)."""
        while True:
            msg = self.poll()
            if msg is not None:
                yield msg
            elif self._bridge.poll():
                # What was published before the bridge went is already here or lost.
                while (msg := self.poll(0)) is not None:
                    yield msg
                return

    def close(self) -> None:
        """Undeclare everything and close the session."""
        session, self._session = getattr(self, "_session", None), None
        if session is not None:
            session.close()

    def __enter__(self) -> "ZenohTap":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve_remote(agent: Any, run_id: Optional[str], vehicle: Union[str, int],
                 connect: str, secret: Optional[str]) -> None:
    """`Agent.run(…, connect=…, secret=…)`: join run `run_id` through its bridge at `connect`
    with the vehicle's `secret` and drive `vehicle` to the end. Raises `ShoalError`."""
    if not run_id:
        raise ShoalError("a remote agent needs the run id (shoal ps on the run's host)")
    if not secret:
        raise ShoalError("a remote agent needs its vehicle's secret (the run prints it)")
    user, _ = credential(secret)
    seat = user[len("vehicle-"):] if user.startswith("vehicle-") else ""
    if not seat.isdigit():
        raise ShoalError(f"{user} is no vehicle's user (the run prints a vehicle-<id> secret "
                         "for each external vehicle)")
    session = open_session(connect, secret)
    try:
        _drive_remote(agent, session, run_id, vehicle, connect, int(seat))
    finally:
        session.close()


def _drive_remote(agent: Any, session: Any, run_id: str, vehicle: Union[str, int],
                  connect: str, seat: int) -> None:
    if isinstance(vehicle, int):
        request = p.JoinRequest.new(os.getpid(), vehicle_id=vehicle)
    else:
        request = p.JoinRequest.new(os.getpid(), name=vehicle)
    replies = session.get(key(run_id, f"join/{seat}"), payload=bytes(request),
                          timeout=JOIN_PATIENCE_S)
    reply = None
    for answer in replies:
        if answer.ok is None:
            raise ShoalError(f"the join failed: {answer.err.payload.to_string()}", 3)
        data = bytes(answer.ok.payload.to_bytes())
        if len(data) != ctypes.sizeof(p.JoinReply):
            raise ShoalError(f"the join reply has {len(data)} bytes, not "
                             f"{ctypes.sizeof(p.JoinReply)}", 3)
        reply = p.JoinReply.from_buffer_copy(data)
        break
    if reply is None:
        raise ShoalError(f"no run {run_id} answers at {connect} "
                         f"(is it running with --listen {connect}?)")
    if reply.status != p.JOIN_ACCEPTED:
        raise ShoalError(f"the run refused the join: {reply.message_text()}")
    agent._accept(reply, None, vehicle if isinstance(vehicle, str) else f"node {vehicle}")
    agent.setup()
    ticks = _Inbox(session, key(run_id, f"agent/{agent.id}/tick"))
    zenoh = _zenoh()
    commands = session.declare_publisher(key(run_id, f"agent/{agent.id}/command"),
                                         congestion_control=zenoh.CongestionControl.BLOCK)
    bridge = _Liveliness(session, run_id)
    # Declared last: the bridge starts the ticks once it sees it, and the subscriber is up.
    token = session.liveliness().declare_token(key(run_id, f"alive/agent/{agent.id}"))
    head_size = ctypes.sizeof(TickIn)
    size = ctypes.sizeof(p.Delivery)
    next_tick = reply.start_tick
    while next_tick < reply.ticks:
        sample = ticks.get(POLL_S)
        if sample is None:
            if bridge.poll():
                raise ShoalError(f"the run's bridge left at tick {next_tick}", 3)
            continue
        data = bytes(sample.payload.to_bytes())
        head = TickIn.from_buffer_copy(data[:head_size])
        if len(data) != head_size + head.deliveries * size or not head.has_own:
            raise ShoalError(f"a tick message of {len(data)} bytes does not hold the vehicle's "
                             f"state and {head.deliveries} deliveries", 3)
        inbox: List[p.Delivery] = (list((p.Delivery * head.deliveries)
                                        .from_buffer_copy(data[head_size:]))
                                   if head.deliveries else [])
        command, msg = agent._outputs(head.tick, head.own, inbox)
        commands.put(bytes(command) + bytes(msg))
        next_tick = head.tick + 1
    until = time.monotonic() + LINGER_S
    while time.monotonic() < until and not bridge.poll():
        time.sleep(POLL_S)
    token.undeclare()


def main(argv: Optional[List[str]] = None) -> int:
    """`python3 -m shoal.remote`: print a remote run's states, tick by tick."""
    ap = argparse.ArgumentParser(
        prog="python3 -m shoal.remote",
        description="Print the states of a Shoal simulation opened to the network (--listen).")
    ap.add_argument("run_id", help="the run to watch (shoal ps on its host)")
    ap.add_argument("--connect", required=True, help="the run's zenoh endpoint, e.g. "
                    "tcp/10.0.0.5:7447")
    ap.add_argument("--secret", required=True, help="the taps' secret, as the run printed it "
                    "(tap:…)")
    ap.add_argument("--ticks", type=int, default=0, help="stop after N messages (0: never)")
    ap.add_argument("--records", action="store_true", help="read `records`, not `states`")
    ap.add_argument("--precise", action="store_true", help="x and y with every digit")
    args = ap.parse_args(argv)
    try:
        if args.ticks < 0:
            raise ShoalError("--ticks must be at least 0")
        def kinds_of(msg):
            # The bridge carries no roster: a state's DOF tells the kind.
            states = [m.state if args.records else m for m in msg.items]
            return {s.id: "usv" if s.dof == 3 else "auv" for s in states}

        with ZenohTap(args.run_id, args.connect, args.secret,
                      "records" if args.records else "states") as tap:
            return print_messages(tap, kinds_of, args.records, args.precise, args.ticks)
    except ShoalError as e:
        print(f"error: {e}", file=sys.stderr)
        return e.code


if __name__ == "__main__":
    sys.exit(main())
