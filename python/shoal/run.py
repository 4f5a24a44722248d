"""Finding a running Shoal simulation and talking to its iceoryx2 services.

Every process-engine run (`shoal run`) registers itself in `<tmp>/shoal/runs/<run id>.json`
(docs/protocol.md §2) and keeps all its shared memory under names derived from the run id:
the iceoryx2 prefix `shoal_<id>_` and the root folder `/dev/shm/shoal_<id>_root/`. `attach()`
reads that registry (or asks a `shoal` binary with `shoal ps --json`), keeps only runs whose
orchestrator is alive, and returns a `Run` that builds iceoryx2 nodes of that run's
configuration. Nothing here needs the iceoryx2 bindings until a node is made.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Union

from .protocol import PROTOCOL_VERSION


class ShoalError(Exception):
    """A problem the user can act on, with a one-line message (printed as `error: ...`).
    `code` is the exit status a command-line tool should use: 2 bad input or refused, 3 the
    run failed or ended under us."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class Vehicle:
    """One vehicle of a run, as the registry lists it."""

    id: int
    name: str
    kind: str  # "usv" or "auv"
    external: bool = False


@dataclass
class Run:
    """A running simulation: where its shared memory is and what it simulates."""

    run_id: str
    pid: int
    prefix: str
    root: str
    dt: float
    ticks: int
    vehicles: List[Vehicle] = field(default_factory=list)
    scenario: str = ""
    pace: str = ""
    out_dir: str = ""
    protocol_version: int = PROTOCOL_VERSION
    #: The recorder's next tick at the orchestrator's last heartbeat (every 0.5 s).
    tick: int = 0
    #: `/proc/<pid>/stat` start time of the orchestrator, when the registry gave it: a recycled
    #: pid is then not mistaken for the run.
    pid_start: Optional[int] = None

    def alive(self) -> bool:
        """Whether the run is still going: its orchestrator lives and its root folder exists
        (the orchestrator removes it when the run ends)."""
        start = process_start(self.pid)
        if start is None or (self.pid_start is not None and start != self.pid_start):
            return False
        return os.path.isdir(self.root)

    def vehicle(self, key: Union[int, str]) -> Vehicle:
        """The vehicle with this node id or name."""
        for v in self.vehicles:
            if v.id == key or v.name == key:
                return v
        names = ", ".join(f'{v.id} "{v.name}"' for v in self.vehicles) or "none"
        raise ShoalError(f"run {self.run_id} has no vehicle {key!r} (it has {names})")

    def config(self) -> Any:
        """The run's iceoryx2 configuration: iceoryx2's defaults with the run's prefix and root,
        and no dead-node clean-up on destruction (the orchestrator cleans up a run itself;
        docs/protocol.md §2)."""
        iox = bindings()
        cfg = iox.config.default()
        cfg.global_cfg.prefix = iox.FileName.new(self.prefix)
        cfg.global_cfg.root_path = iox.Path.new(self.root)
        cfg.global_cfg.node.cleanup_dead_nodes_on_destruction = False
        return cfg

    def node(self, name: str) -> Any:
        """An iceoryx2 node of this run. Signal handling stays Python's, so Ctrl-C raises
        `KeyboardInterrupt` instead of being swallowed by iceoryx2."""
        iox = bindings()
        try:
            return (
                iox.NodeBuilder.new()
                .name(iox.NodeName.new(name))
                .config(self.config())
                .signal_handling_mode(iox.SignalHandlingMode.Disabled)
                .create(iox.ServiceType.Ipc)
            )
        except iox_errors() as e:
            raise ShoalError(f"cannot join run {self.run_id} as node {name}: {e!r}", 3) from e


_bindings: Any = None


def bindings() -> Any:
    """The iceoryx2 module, imported on first use (with a clear error when it is missing) and
    with its logging cut to errors."""
    global _bindings
    if _bindings is None:
        try:
            import iceoryx2
        except ImportError as e:
            raise ShoalError(
                "the iceoryx2 Python bindings are missing: python3 -m pip install iceoryx2==0.10.0"
            ) from e
        iceoryx2.set_log_level(iceoryx2.LogLevel.Error)
        _bindings = iceoryx2
    return _bindings


def iox_errors() -> tuple:
    """Every exception type the bindings raise (they have one per failing call)."""
    iox = bindings()
    found = []
    for name in dir(iox):
        obj = getattr(iox, name)
        if isinstance(obj, type) and issubclass(obj, Exception):
            found.append(obj)
    return tuple(found) or (RuntimeError,)


def process_start(pid: int) -> Optional[int]:
    """The start time of process `pid` (field 22 of `/proc/<pid>/stat`), None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8", errors="replace") as f:
            stat = f.read()
    except OSError:
        return None
    # The command may contain spaces and parentheses: the fields start after the last ')'.
    rest = stat.rsplit(")", 1)[-1].split()
    try:
        return int(rest[19])
    except (IndexError, ValueError):
        return None


def registry_dir() -> str:
    """`<tmp>/shoal/runs`, where every run registers (Rust's `std::env::temp_dir()`)."""
    return os.path.join(tempfile.gettempdir(), "shoal", "runs")


def _vehicles(raw: Sequence[Dict[str, Any]]) -> List[Vehicle]:
    return [
        Vehicle(int(v["id"]), str(v["name"]), str(v["kind"]), bool(v.get("external", False)))
        for v in raw
    ]


def _from_registry(entry: Dict[str, Any]) -> Run:
    run_id = str(entry["run_id"])
    return Run(
        run_id=run_id,
        pid=int(entry["pid"]),
        prefix=f"shoal_{run_id}_",
        root=f"/dev/shm/shoal_{run_id}_root/",
        dt=float(entry["dt"]),
        ticks=int(entry["ticks"]),
        vehicles=_vehicles(entry.get("vehicles", [])),
        scenario=str(entry.get("scenario", "")),
        pace=str(entry.get("pace", "")),
        out_dir=str(entry.get("out_dir", "")),
        protocol_version=int(entry.get("protocol_version", 0)),
        tick=int(entry.get("tick", 0)),
        pid_start=entry.get("pid_start"),
    )


def _from_ps(entry: Dict[str, Any]) -> Run:
    root = str(entry["iceoryx2"]["root"])
    return Run(
        run_id=str(entry["run_id"]),
        pid=int(entry["pid"]),
        prefix=str(entry["iceoryx2"]["prefix"]),
        root=root if root.endswith("/") else root + "/",
        dt=float(entry["dt_s"]),
        ticks=int(entry["ticks"]),
        vehicles=_vehicles(entry.get("vehicles", [])),
        scenario=str(entry.get("scenario", "")),
        pace=str(entry.get("pace", "")),
        out_dir=str(entry.get("out_dir", "")),
        protocol_version=int(entry.get("protocol_version", 0)),
        tick=int(entry.get("tick", 0)),
    )


def registered_runs() -> List[Run]:
    """Every run in the registry whose orchestrator is alive, oldest first. A file that cannot
    be read or parsed (being rewritten, or from another Shoal) is skipped."""
    runs = []
    try:
        names = sorted(os.listdir(registry_dir()))
    except OSError:
        return []
    for name in names:
        if not name.endswith(".json") or name.startswith("."):
            continue
        try:
            with open(os.path.join(registry_dir(), name), encoding="utf-8") as f:
                entry = json.load(f)
            run = _from_registry(entry)
            started = float(entry.get("started_unix_s", 0.0))
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if run.alive():
            runs.append((started, run))
    return [r for _, r in sorted(runs, key=lambda x: x[0])]


def ps_runs(shoal: str) -> List[Run]:
    """The runs `shoal ps --json` lists (the binary checks liveness itself)."""
    try:
        out = subprocess.run([shoal, "ps", "--json"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise ShoalError(f"cannot run `{shoal} ps --json`: {e}") from e
    if out.returncode != 0:
        raise ShoalError(f"`{shoal} ps --json` failed: {out.stderr.strip()}")
    try:
        return [_from_ps(r) for r in json.loads(out.stdout)["runs"]]
    except (ValueError, KeyError, TypeError) as e:
        raise ShoalError(f"`{shoal} ps --json` printed something unexpected: {e}") from e


def attach(run_id: Optional[str] = None, shoal: Optional[str] = None) -> Run:
    """The running simulation `run_id` (the only one running when None), from the registry, or
    from `shoal ps --json` when `shoal` names a binary. Raises `ShoalError` when there is no
    such run, when several run and none is named, or when the run speaks another protocol."""
    runs = ps_runs(shoal) if shoal else registered_runs()
    if run_id is None:
        if not runs:
            raise ShoalError("no simulation is running (start one with `shoal run`)")
        if len(runs) > 1:
            ids = ", ".join(r.run_id for r in runs)
            raise ShoalError(f"{len(runs)} simulations are running ({ids}); name one")
        run = runs[0]
    else:
        found = [r for r in runs if r.run_id == run_id]
        if not found:
            raise ShoalError(f"no running simulation has run id {run_id} (`shoal ps` lists them)")
        run = found[0]
    if run.protocol_version != PROTOCOL_VERSION:
        raise ShoalError(
            f"run {run.run_id} speaks protocol {run.protocol_version}, "
            f"this client speaks {PROTOCOL_VERSION}"
        )
    return run
