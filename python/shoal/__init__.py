"""Shoal's Python client: find a running simulation, read it (`Tap`), or drive one of its
vehicles from Python (`Agent`), over the run's iceoryx2 shared memory.

The payload layouts and the tick contract are docs/protocol.md; `shoal.protocol` mirrors every
payload with `ctypes`. Importing this package needs no iceoryx2 bindings; opening a port does
(PyPI `iceoryx2==0.10.0`). `Tap` and `Agent` load their modules on first use, so that
`python3 -m shoal.tap` runs the module once.
"""

from typing import Any

from .protocol import PROTOCOL_VERSION
from .run import Run, ShoalError, Vehicle, attach

_LAZY = {
    "Tap": "tap",
    "TickMessage": "tap",
    "Agent": "agent",
    "LeaderReference": "agent",
    "RunEnded": "agent",
}

__all__ = ["PROTOCOL_VERSION", "Run", "ShoalError", "Vehicle", "attach", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'shoal' has no attribute {name!r}")
