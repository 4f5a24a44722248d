"""Drive one vehicle of a running simulation from Python: an external agent.

    import sys
    from shoal import Agent

    class Idle(Agent):
        def step(self, t, state, deliveries):
            return [0.0] * self.dof            # tau, native layout (N, N·m)

    sys.exit(Idle().run(vehicle="USV 2"))      # the run: shoal run --external "USV 2"

The run must have been started with the vehicle left to an outside agent
(`shoal run --external NAME`). `Agent.run` then does the join handshake (service `join`,
docs/protocol.md), opens the agent's ports, and runs the tick contract of §5.2 for every tick
the orchestrator hands it: wait for the tick's deliveries (a closed-loop follower) and states,
call `step`, publish the command (and the sample message every graph agent owes the channel
each tick), wake the plant and the channel. After its last tick it reports done and lingers
with every port open until the run ends (iceoryx2 drops a publisher's unread samples when the
publisher goes), then returns 0.

`step(t, state, deliveries)` returns τ (a sequence of `self.dof` floats) or `(τ, sample)` with
`sample` a `StateSample` (see `state_sample()`) or None. The agent fills in the sample's
sender, sequence number and send time, and keeps the newest valid leader estimate of every
delivery in `self.leader`; `reference(t)` extrapolates it to t and adds the vehicle's slot.
`step` must return within the run's `tick_timeout_s` (`shoal run --external-timeout`, 5 s by
default) or the run declares the agent gone; the run waits for it every tick, so its speed is
the run's speed (about 1 800 ticks/s for the PD example on a 2-core machine).

Waiting follows §5.3: the agent polls, then parks (writes the tick it waits for into its park
word `park/agent-<id>` and blocks on `wake/agent-<id>` in slices of 100 ms). As a waker it
notifies `wake/plant` after every command and `wake/channel` after every sample message without
reading their park words: a wake-up of a process that is not parked is harmless (it polls and
parks again), and it needs no memory fence between the publish and the read, which Python has
no way to issue. A run without a park word for the agent gets a polling agent instead.
"""

from __future__ import annotations

import ctypes
import math
import os
import signal
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, List, Optional, Sequence, Tuple, Union

from . import protocol as p
from .run import Run, ShoalError, attach, bindings, iox_errors

#: How long the join waits for the orchestrator's answer, s.
JOIN_TIMEOUT_S = 10.0
#: Backstop of the first wait (it also covers the start-up of every other process) and of every
#: later one, s (as the run's own children, docs/protocol.md §5.4).
FIRST_WAIT_S = 60.0
WAIT_S = 90.0
#: Longest block on the listener before looking again (the safety net of §5.3), s.
PARK_SLICE_S = 0.1
#: How long a wait polls (yielding the CPU in between) before it parks, s.
POLL_S = 50e-6

#: What `step` may return.
StepResult = Union[Sequence[float], Tuple[Sequence[float], Optional[p.StateSample]]]


class RunEnded(ShoalError):
    """The run ended (or its orchestrator went away) before this agent's last tick."""

    def __init__(self, message: str) -> None:
        super().__init__(message, 3)


class _Terminated(Exception):
    """SIGTERM arrived: leave like on Ctrl-C."""


@dataclass
class LeaderReference:
    """The leader's motion extrapolated to `t`, full layout ([x, y, z, φ, θ, ψ] and inertial
    rates), optionally moved by a formation offset."""

    t: float
    eta: List[float]
    eta_dot: List[float]
    eta_ddot: List[float]


def extrapolate(est: p.LeaderEstimate, t: float) -> LeaderReference:
    """The second-order hold of a leader estimate (as the Rust followers use it):
    η₀(t) = η + η̇Δ + ½η̈Δ², η̇₀(t) = η̇ + η̈Δ, Δ = t − t_origin. It compensates the delay of
    the broadcast the estimate came from."""
    d = t - est.t_origin
    eta = [est.eta[i] + est.eta_dot[i] * d + 0.5 * est.eta_ddot[i] * d * d for i in range(6)]
    eta_dot = [est.eta_dot[i] + est.eta_ddot[i] * d for i in range(6)]
    return LeaderReference(t, eta, eta_dot, list(est.eta_ddot))


def inertial(state: p.VehicleState) -> Tuple[List[float], List[float]]:
    """η and η̇ = J(η)ν of a vehicle state in the full layout (what a `StateSample` carries)."""
    eta, nu = state.eta, state.nu
    if state.dof == 3:
        x, y, psi = eta[0], eta[1], eta[2]
        u, v, r = nu[0], nu[1], nu[2]
        c, s = math.cos(psi), math.sin(psi)
        return [x, y, 0.0, 0.0, 0.0, psi], [u * c - v * s, u * s + v * c, 0.0, 0.0, 0.0, r]
    phi, theta, psi = eta[3], eta[4], eta[5]
    u, v, w, pp, q, r = (nu[i] for i in range(6))
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    # Linear: R(φ,θ,ψ) [u, v, w]; angular: T(φ,θ) [p, q, r] (docs/models.md §3).
    xd = cp * ct * u + (-sp * cf + cp * st * sf) * v + (sp * sf + cp * cf * st) * w
    yd = sp * ct * u + (cp * cf + sf * st * sp) * v + (-cp * sf + st * sp * cf) * w
    zd = -st * u + ct * sf * v + ct * cf * w
    tt = st / ct
    phid = pp + sf * tt * q + cf * tt * r
    thetad = cf * q - sf * r
    psid = sf / ct * q + cf / ct * r
    return [eta[i] for i in range(6)], [xd, yd, zd, phid, thetad, psid]


def _copy(t: type, address: int) -> Any:
    """A copy of the `t` at `address` (shared memory must not be kept past its sample)."""
    out = t()
    ctypes.memmove(ctypes.addressof(out), address, ctypes.sizeof(t))
    return out


class _Ports:
    """Everything the agent opened, dropped in reverse order on `close()`."""

    def __init__(self) -> None:
        self._held: List[Any] = []

    def keep(self, obj: Any) -> Any:
        self._held.append(obj)
        return obj

    def close(self) -> None:
        while self._held:
            obj = self._held.pop()
            delete = getattr(obj, "delete", None)
            if delete is not None:
                delete()


class _Parker:
    """The agent's side of §5.3: its park word and its wake-up listener. Without a park word
    (a run that has none for this agent) it polls with short sleeps instead."""

    def __init__(self, iox: Any, node: Any, ports: _Ports, who: str) -> None:
        self.iox = iox
        self.slice = iox.Duration.from_secs_f64(PARK_SLICE_S)
        self.entry: Any = None
        try:
            events = ports.keep(
                node.service_builder(iox.ServiceName.new(f"wake/{who}")).event().open()
            )
            self.listener = ports.keep(events.listener_builder().create())
            board = ports.keep(
                node.service_builder(iox.ServiceName.new(f"park/{who}"))
                .blackboard_opener(ctypes.c_uint64)
                .open()
            )
            self.writer = ports.keep(board.writer_builder().create())
            self.entry = ports.keep(self.writer.entry(ctypes.c_uint64(0), p.ParkWord))
        except iox_errors():
            self.entry = None

    def release(self) -> None:
        """Give the park word up (a scripted crash: an agent started in its place needs it)."""
        for obj in (self.entry, getattr(self, "writer", None)):
            if obj is not None:
                obj.delete()
        self.entry = None

    def park(self, tick: int) -> None:
        """Publish "waiting for `tick`" (or `NOT_PARKED`). On x86-64 the blackboard update ends
        in a locked read-modify-write, a full fence, so the look at the data that follows cannot
        pass it: the Dekker pairing of §5.3 holds without an explicit fence."""
        if self.entry is not None:
            self.entry.update_with_copy(p.ParkWord(tick))

    def wait(self, tick: int, ready: Callable[[], bool], deadline: float,
             gone: Callable[[], Optional[str]], what: str) -> None:
        """Until `ready()` (which drains its subscriber without blocking) says tick `tick`'s
        data is there. Raises `RunEnded` when `gone()` names a reason, `ShoalError` at the
        deadline (time.monotonic())."""
        until = time.monotonic() + POLL_S
        while True:
            if ready():
                return
            if time.monotonic() > until:
                break
            os.sched_yield()
        try:
            while True:
                self.park(tick)
                if ready():
                    return
                reason = gone()
                if reason:
                    raise RunEnded(f"{reason} while this agent waited for {what} of tick {tick}")
                if time.monotonic() > deadline:
                    raise ShoalError(f"no {what} for tick {tick} in time", 3)
                if self.entry is None:
                    time.sleep(0.0002)
                    continue
                try:
                    self.listener.timed_wait(self.slice)
                except self.iox.ListenerWaitError:
                    pass  # a signal ended the block; Python raises it (Ctrl-C) at once
                if ready():
                    return
        finally:
            self.park(p.NOT_PARKED)


class Agent:
    """An external agent: subclass it, write `step`, call `run`.

    After the join these attributes describe the vehicle: `id`, `name`, `dof` (3 USV, 6 AUV),
    `dt`, `ticks` (K), `offset` (its formation slot h, NED m), `tau_max` (the scenario's
    per-channel limits, native layout, or None), `reply` (the whole `JoinReply`), `run_info`
    (the `Run`), and, as ticks go, `tick` and `leader` (the newest valid leader estimate heard,
    or None).
    """

    def __init__(self) -> None:
        self.reply: Optional[p.JoinReply] = None
        self.run_info: Optional[Run] = None
        self.id = 0
        self.name = ""
        self.dof = 0
        self.dt = 0.0
        self.ticks = 0
        self.tick = 0
        self.offset: List[float] = [0.0, 0.0, 0.0]
        self.tau_max: Optional[List[float]] = None
        self.leader: Optional[p.LeaderEstimate] = None
        self._seq = 0

    # -- what a subclass writes ------------------------------------------------------------

    def setup(self) -> None:
        """Called once after the join, before the first tick (the attributes are set)."""

    def step(self, t: float, state: p.VehicleState,
             deliveries: List[p.Delivery]) -> StepResult:
        """The controller: τ for [t, t + dt) from the vehicle's state at t and the sample copies
        that arrived this tick (empty for an open-loop vehicle). Returns τ, or (τ, sample)."""
        raise NotImplementedError("an Agent subclass writes step(self, t, state, deliveries)")

    # -- helpers for step ------------------------------------------------------------------

    def leader_at(self, t: float) -> Optional[LeaderReference]:
        """The held leader estimate extrapolated to t, or None before the leader was heard."""
        return extrapolate(self.leader, t) if self.leader is not None else None

    def reference(self, t: float) -> Optional[LeaderReference]:
        """The vehicle's formation slot at t: the extrapolated leader plus `offset` (x, y, z;
        the heading is the leader's), or None before the leader was heard."""
        ref = self.leader_at(t)
        if ref is not None:
            for i in range(3):
                ref.eta[i] += self.offset[i]
        return ref

    def state_sample(self, t: float, state: p.VehicleState,
                     hold: int = p.HOLD_ZERO_ORDER) -> p.StateSample:
        """A sample of the vehicle's own state at t (η, η̇ full layout) carrying the held leader
        estimate, for `step` to return when its trigger fires. The agent sets sender, seq and
        t_sent when it sends it."""
        eta, eta_dot = inertial(state)
        s = p.StateSample(sender=self.id, hold=hold, t_sent=t,
                          eta=p.dof6(eta), eta_dot=p.dof6(eta_dot))
        if self.leader is not None:
            s.leader = self.leader
        return s

    def clamp(self, tau: Sequence[float]) -> List[float]:
        """τ cut to ±`tau_max` per channel (what the plant does anyway, when the scenario has
        limits); a channel without a limit, or every channel without `tau_max`, unchanged."""
        limits = self.tau_max or []
        return [max(-limits[i], min(limits[i], float(x))) if i < len(limits) else float(x)
                for i, x in enumerate(tau)]

    def log(self, message: str) -> None:
        """One line on stderr, named after the vehicle."""
        print(f"agent {self.name or '?'}: {message}", file=sys.stderr, flush=True)

    # -- running ---------------------------------------------------------------------------

    def run(self, run_id: Optional[str] = None, vehicle: Union[str, int] = "USV 2",
            shoal: Optional[str] = None, connect: Optional[str] = None,
            secret: Optional[str] = None) -> int:
        """Join run `run_id` (the only one running when None) as the agent of `vehicle` (name
        or node id) and drive it to the end. Returns the exit status: 0 done, 2 bad input or
        join refused, 3 the run failed or ended early, 130 Ctrl-C or SIGTERM. Every failure is
        one `error:` line on stderr; every port is dropped before it returns. With `connect`
        (a zenoh endpoint such as `tcp/10.0.0.5:7447`) it joins over the network through the
        bridge of a run started with `shoal run --listen` (`shoal.remote`; needs `run_id` and
        the `eclipse-zenoh` package) with the vehicle's `secret` as the run printed it."""
        previous = None
        try:
            previous = signal.signal(signal.SIGTERM, _raise_terminated)
        except ValueError:
            pass  # not the main thread: leave SIGTERM alone
        try:
            if connect is None:
                self.serve(run_id, vehicle, shoal)
            else:
                from .remote import serve_remote

                serve_remote(self, run_id, vehicle, connect, secret)
            return 0
        except ShoalError as e:
            print(f"error: {e}", file=sys.stderr)
            return e.code
        except (KeyboardInterrupt, _Terminated):
            if self.reply is not None:
                self.log(f"interrupted at tick {self.tick}; leaving the run")
            return 130
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)

    def serve(self, run_id: Optional[str] = None, vehicle: Union[str, int] = "USV 2",
              shoal: Optional[str] = None) -> None:
        """`run` without the exit status: raises `ShoalError` (and `KeyboardInterrupt`)."""
        run = attach(run_id, shoal)
        iox = bindings()
        ports = _Ports()
        try:
            node = ports.keep(run.node(f"external-{os.getpid()}"))
            pending = self._join(iox, node, ports, run, vehicle)
            self._drive(iox, node, ports, run, pending)
        except iox_errors() as e:
            raise ShoalError(f"iceoryx2 failed in run {run.run_id}: {e!r}", 3) from e
        finally:
            ports.close()

    # -- internals -------------------------------------------------------------------------

    def _join(self, iox: Any, node: Any, ports: _Ports, run: Run,
              vehicle: Union[str, int]) -> Any:
        """Ask the orchestrator for `vehicle`; returns the pending response, which must stay
        alive for the whole run (the orchestrator drops its side when the run ends)."""
        try:
            service = ports.keep(
                node.service_builder(iox.ServiceName.new("join"))
                .request_response(p.JoinRequest, p.JoinReply)
                .open()
            )
        except iox_errors() as e:
            raise ShoalError(
                f"run {run.run_id} takes no external agents (no join service: start it with "
                f"`shoal run --external NAME`): {e!r}"
            ) from e
        # A request sent before the orchestrator's server exists reaches nobody: the service is
        # created a moment before the server, and an agent started with the run can fall in
        # between.
        until = time.monotonic() + JOIN_TIMEOUT_S
        while service.dynamic_config.number_of_servers == 0:
            if time.monotonic() > until:
                raise ShoalError(f"run {run.run_id} has no join server after "
                                 f"{JOIN_TIMEOUT_S:.0f} s", 3)
            time.sleep(0.005)
        client = ports.keep(service.client_builder().create())
        if isinstance(vehicle, int):
            request = p.JoinRequest.new(os.getpid(), vehicle_id=vehicle)
        else:
            request = p.JoinRequest.new(os.getpid(), name=vehicle)
        pending = ports.keep(client.send_copy(request))
        until = time.monotonic() + JOIN_TIMEOUT_S
        while True:
            response = pending.receive()
            if response is not None:
                reply = _copy(p.JoinReply, response.payload_ptr)
                del response
                break
            if time.monotonic() > until:
                raise ShoalError(f"run {run.run_id} did not answer the join within "
                                 f"{JOIN_TIMEOUT_S:.0f} s", 3)
            if not run.alive():
                raise RunEnded(f"run {run.run_id} ended before it answered the join")
            time.sleep(0.01)
        if reply.status != p.JOIN_ACCEPTED:
            raise ShoalError(reply.message_text() or f"run {run.run_id} refused the join")
        self._accept(reply, run, next((v.name for v in run.vehicles if v.id == reply.vehicle_id),
                                      str(vehicle)))
        return pending

    def _accept(self, reply: p.JoinReply, run: Optional[Run], name: str) -> None:
        """Take the vehicle an accepted join reply describes."""
        if reply.protocol_version != p.PROTOCOL_VERSION:
            raise ShoalError(f"the run speaks protocol {reply.protocol_version}, "
                             f"this agent {p.PROTOCOL_VERSION}")
        self.reply = reply
        self.run_info = run
        self.id = reply.vehicle_id
        self.name = name
        self.dof = reply.dof
        self.dt = reply.dt
        self.ticks = reply.ticks
        self.offset = list(reply.follower.offset_ned_m)
        f = reply.follower
        n = min(f.tau_max_len, 6) if f.has_tau_max else 0
        self.tau_max = [f.tau_max[i] for i in range(n)] if n else None
        self.leader = None
        self._seq = 0
        if reply.message_len:
            self.log(reply.message_text())

    def _outputs(self, k: int, state: p.VehicleState, inbox: List[p.Delivery]
                 ) -> Tuple[p.Command, p.SampleMsg]:
        """Tick k: `step` on the tick's inputs, as the command and the sample message the
        agent owes the plant and the channel."""
        self.tick = k
        self._ingest(inbox)
        t = k * self.dt
        started = time.perf_counter_ns()
        tau, sample = self._call_step(t, state, inbox)
        compute_ns = min(time.perf_counter_ns() - started, 2**32 - 1)
        command = p.Command(tick=k, id=self.id, compute_ns=compute_ns, tau=p.dof6(tau))
        msg = p.SampleMsg(tick=k, sender=self.id)
        if sample is not None:
            # Kind 0 (no DAFTC telemetry); `triggered` and `sample_seq` still say the truth.
            command.telemetry.triggered = 1
            command.telemetry.sample_seq = self._seq
            sample.sender = self.id
            sample.seq = self._seq
            sample.t_sent = t
            msg.triggered = 1
            msg.sample = sample
            self._seq += 1
        return command, msg

    def _drive(self, iox: Any, node: Any, ports: _Ports, run: Run, pending: Any) -> None:
        """Open the agent's ports, announce them, run the ticks, report done and linger."""
        reply = self.reply
        assert reply is not None
        name = iox.ServiceName.new
        self.setup()

        def ticked(service: str, element: type) -> Any:
            factory = ports.keep(
                node.service_builder(name(service))
                .publish_subscribe(iox.Slice[element])
                .user_header(p.TickHeader)
                .open()
            )
            buffer = factory.static_config.subscriber_max_buffer_size
            return ports.keep(factory.subscriber_builder().buffer_size(buffer).create())

        def publisher(service: str, payload: type) -> Any:
            factory = ports.keep(
                node.service_builder(name(service)).publish_subscribe(payload).open()
            )
            return ports.keep(
                factory.publisher_builder()
                .max_loaned_samples(1)
                .backpressure_strategy(iox.BackpressureStrategy.DiscardData)
                .create()
            )

        def notifier(who: str) -> Any:
            events = ports.keep(node.service_builder(name(f"wake/{who}")).event().open())
            return ports.keep(events.notifier_builder().create())

        states = ticked("states", p.VehicleState)
        deliveries = ticked(f"deliveries/{self.id}", p.Delivery) if reply.receives else None
        commands = publisher("commands", p.Command)
        samples = publisher("samples", p.SampleMsg) if reply.sends_samples else None
        wake_plant = notifier("plant")
        wake_channel = notifier("channel") if reply.sends_samples else None
        parker = _Parker(iox, node, ports, f"agent-{self.id}")
        ready_factory = ports.keep(
            node.service_builder(name("ready")).publish_subscribe(p.Ready).open()
        )
        ready = ports.keep(ready_factory.publisher_builder().create())
        hello = p.Ready(role=p.READY_AGENT, id=self.id, pid=os.getpid(), phase=p.PHASE_READY)
        ready.send_copy(hello)

        def gone() -> Optional[str]:
            if not pending.is_connected:
                return f"run {run.run_id} ended"
            if not _pid_alive(reply.orchestrator_pid or run.pid):
                return f"the orchestrator of run {run.run_id} is gone"
            return None

        stop = min(reply.stop_tick, reply.ticks)
        first = True
        inbox: List[p.Delivery] = []
        own: List[p.VehicleState] = []
        for k in range(reply.start_tick, stop):
            self.tick = k
            deadline = time.monotonic() + (FIRST_WAIT_S if first else WAIT_S)
            first = False
            if deliveries is not None:
                inbox = []
                parker.wait(k, lambda: _take(deliveries, k, p.Delivery, inbox, "deliveries"),
                            deadline, gone, "deliveries")
            own.clear()
            parker.wait(k, lambda: _take(states, k, p.VehicleState, own, "states",
                                         reply.vehicle_slot),
                        deadline, gone, "states")
            command, msg = self._outputs(k, own[0], inbox)
            commands.send_copy(command)
            wake_plant.notify()
            if samples is not None:
                samples.send_copy(msg)
                wake_channel.notify()
        if stop < reply.ticks:
            # The scenario crashes this agent at `stop` (agent_crash): like the run's own agents
            # it releases its park word before it reports done.
            parker.release()
        ready.send_copy(p.Ready(role=p.READY_AGENT, id=self.id, pid=os.getpid(),
                                phase=p.PHASE_DONE))
        # Parked on a tick that never comes, as the run's own agents linger (§6): the
        # supervisor sees a parked process, and the samples already published stay readable.
        parker.park(reply.ticks)
        while gone() is None:
            time.sleep(0.02)

    def _ingest(self, deliveries: List[p.Delivery]) -> None:
        """Keep the newest valid leader estimate any delivery carries (relayed ones too)."""
        for d in deliveries:
            est = d.sample.leader
            if est.valid and (self.leader is None or est.t_origin > self.leader.t_origin):
                self.leader = p.LeaderEstimate.from_buffer_copy(est)

    def _call_step(self, t: float, state: p.VehicleState, deliveries: List[p.Delivery]
                   ) -> Tuple[List[float], Optional[p.StateSample]]:
        """`step`, with its result checked: τ of `dof` finite numbers, and a sample or None."""
        out = self.step(t, state, deliveries)
        sample = None
        if isinstance(out, tuple) and len(out) == 2 and (
                out[1] is None or isinstance(out[1], p.StateSample)):
            out, sample = out
        try:
            tau = [float(x) for x in out]
        except (TypeError, ValueError) as e:
            raise ShoalError(f"step() returned {out!r}, not a sequence of numbers", 3) from e
        if len(tau) != self.dof or not all(math.isfinite(x) for x in tau):
            raise ShoalError(f"step() at t = {t:.2f} s returned τ = {tau}: it must be "
                             f"{self.dof} finite numbers", 3)
        return tau, sample


def _take(sub: Any, k: int, element: type, out: list, what: str,
          slot: Optional[int] = None) -> bool:
    """Drain `sub` up to the message of tick k; copy its elements (or only element `slot`)
    into `out`. Older messages are skipped; a newer one means the lockstep broke."""
    while True:
        sample = sub.receive()
        if sample is None:
            return False
        tick = sample.user_header().contents.tick
        if tick < k:
            continue
        if tick > k:
            raise ShoalError(f"{what} of tick {tick} came while this agent waited for tick {k}",
                             3)
        n = sample.header.number_of_elements
        base = sample.payload().data_ptr
        size = ctypes.sizeof(element)
        if slot is None:
            out.extend(_copy(element, base + i * size) for i in range(n))
        elif slot < n:
            out.append(_copy(element, base + slot * size))
        else:
            raise ShoalError(f"{what} of tick {k} has {n} entries, no slot {slot}", 3)
        return True


def _pid_alive(pid: int) -> bool:
    return os.path.exists(f"/proc/{pid}")


def _raise_terminated(signum: int, frame: Any) -> None:
    raise _Terminated()
