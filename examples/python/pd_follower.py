#!/usr/bin/env python3
"""A PD formation keeper for one Otter USV follower, driven from Python.

    pip install ./python                     # or PYTHONPATH=python from a checkout
    shoal run --external "USV 2" &           # the paper scenario, USV 2 left to an outside agent
    python3 examples/python/pd_follower.py [RUN_ID] [--vehicle "USV 2"] [--threshold X]
                                           [--shoal PATH]

It joins the run as the vehicle's agent (`shoal.Agent`) and, every tick, steers the USV onto
its formation slot: the leader's pose extrapolated from the newest leader estimate heard (the
leader broadcasts its reference every 0.1 s, relayed by the other followers, each copy 0.1–1.2 s
late) plus the slot offset the join handed over. Heading follows the leader's.

The law, in the body frame {b} (docs/models.md §5), with ψ the USV's heading and R(ψ) its
rotation: the slot error e_b = Rᵀ(p − p_d), the slot's velocity ν_d = Rᵀṗ_d and acceleration
a_d = Rᵀp̈_d, all from the extrapolated leader (velocity and acceleration feed-forward), give

    u̇* = a_d,x + r v − k_d (u − ν_d,x) − k_p e_b,x
    v̇* = a_d,y − r u − k_d (v − ν_d,y) − k_p e_b,y
    ṙ* = ψ̈_d − k_d (r − ψ̇_d) − k_p wrap(ψ − ψ_d)
    τ  = M ν̇* + C(ν) ν + D(ν) ν                (clamped to the scenario's tau_max, if any)

The r v and −r u terms turn the inertial PD (p̈ = p̈_d − k_d ė − k_p e) into body axes, and the
model terms (mass with added mass M, Coriolis C, damping D of the Otter, docs/models.md §5.2)
cancel the vehicle's own dynamics, so each axis behaves as a critically damped second-order
system of natural frequency ω = 2 rad/s. The controller does not know the 0.3 m/s current:
the drag it leaves uncancelled (up to ~25 N in surge, ~70 N in sway) is held by the stiffness
M·k_p at an error of under 0.1 m: RMSE 0.079 m over [50, 100] s of the paper scenario
(tests/tests/python_agent.rs holds it under 0.5 m).

It sends its own state samples with a static trigger, as a graph agent must: a sample at
k = 0, then whenever ‖η − η_sent‖² + ‖η̇ − η̇_sent‖² (full layout) reaches `--threshold`
(default: the scenario's `trigger.threshold`). Each sample relays the leader estimate it holds.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import List, Optional, Sequence, Tuple

from shoal import Agent, ShoalError
from shoal.agent import LeaderReference, inertial
from shoal.protocol import Delivery, StateSample, VehicleState

# The Otter, 3 DOF (docs/models.md §5.1-5.2): M = M_RB + M_A, linear and quadratic damping.
M = [[85.2815210096, 0.0, 0.0],
     [0.0, 162.5, 12.25],
     [0.0, 12.25, 40.044921875]]
D_LIN = [77.5544323484, 162.5, 40.044921875]
D_QUAD = [0.0, 200.836894198, 450.658442299]

#: Natural frequency (rad/s) and damping ratio of every axis.
OMEGA, ZETA = 2.0, 1.0
KP, KD = OMEGA * OMEGA, 2.0 * ZETA * OMEGA


def wrap(angle: float) -> float:
    """An angle in [−π, π): headings are never wrapped, their difference must be."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def pd_tau(eta: Sequence[float], nu: Sequence[float], ref: LeaderReference) -> List[float]:
    """τ = [X, Y, N] that drives an Otter at η = [x, y, ψ], ν = [u, v, r] onto `ref` (the slot,
    full layout: x, y in slots 0, 1, ψ in slot 5), by the law of the module docstring."""
    x, y, psi = eta[0], eta[1], eta[2]
    u, v, r = nu[0], nu[1], nu[2]
    c, s = math.cos(psi), math.sin(psi)

    def body(ax: float, ay: float) -> Tuple[float, float]:
        return c * ax + s * ay, -s * ax + c * ay  # Rᵀ(ψ) of an NED vector

    ex, ey = body(x - ref.eta[0], y - ref.eta[1])
    ud, vd = body(ref.eta_dot[0], ref.eta_dot[1])
    axd, ayd = body(ref.eta_ddot[0], ref.eta_ddot[1])
    acc = [
        axd + r * v - KD * (u - ud) - KP * ex,
        ayd - r * u - KD * (v - vd) - KP * ey,
        ref.eta_ddot[5] - KD * (r - ref.eta_dot[5]) - KP * wrap(psi - ref.eta[5]),
    ]
    # C(ν)ν of M (docs/models.md §3, m2c in 3 DOF) and D(ν)ν.
    a = M[1][1] * v + M[1][2] * r
    coriolis = [-a * r, M[0][0] * u * r, a * u - M[0][0] * u * v]
    nus = [u, v, r]
    return [
        sum(M[i][j] * acc[j] for j in range(3)) + coriolis[i]
        + D_LIN[i] * nus[i] + D_QUAD[i] * abs(nus[i]) * nus[i]
        for i in range(3)
    ]


class PdFollower(Agent):
    """The PD law above plus a static event trigger for its samples."""

    def __init__(self, threshold: Optional[float] = None) -> None:
        super().__init__()
        self.threshold = threshold
        self.sent: Optional[Tuple[List[float], List[float]]] = None

    def setup(self) -> None:
        if self.dof != 3:
            raise ShoalError(f"pd_follower drives a USV (3 DOF); {self.name} has {self.dof}")
        if self.threshold is None:
            configured = self.reply.follower.trigger_threshold if self.reply else 0.0
            self.threshold = configured if configured > 0 else 1.0

    def triggered(self, eta: List[float], eta_dot: List[float]) -> bool:
        """The static trigger: the first tick, then ‖Δη‖² + ‖Δη̇‖² ≥ threshold."""
        if self.sent is None:
            return True
        last_eta, last_dot = self.sent
        xi = sum((a - b) ** 2 for a, b in zip(eta, last_eta))
        xi += sum((a - b) ** 2 for a, b in zip(eta_dot, last_dot))
        return xi >= self.threshold

    def step(self, t: float, state: VehicleState, deliveries: List[Delivery]
             ) -> Tuple[List[float], Optional[StateSample]]:
        eta, eta_dot = inertial(state)
        sample = None
        if self.triggered(eta, eta_dot):
            self.sent = (eta, eta_dot)
            sample = self.state_sample(t, state)
        ref = self.reference(t)
        if ref is None:  # the leader not heard yet: no reference to steer to
            return [0.0, 0.0, 0.0], sample
        return self.clamp(pd_tau(state.eta, state.nu, ref)), sample


def main() -> int:
    ap = argparse.ArgumentParser(description="A PD formation keeper for one USV follower.")
    ap.add_argument("run_id", nargs="?", help="the run to join (default: the only one running)")
    ap.add_argument("--vehicle", default="USV 2", help="the vehicle's name or id (default USV 2)")
    ap.add_argument("--threshold", type=float, default=None,
                    help="static trigger threshold on ‖Δη‖² + ‖Δη̇‖² (default: the scenario's)")
    ap.add_argument("--shoal", default=None, help="find the run with `PATH ps --json`")
    ap.add_argument("--connect", default=None,
                    help="join over zenoh through the bridge of a run started with --listen, "
                         "e.g. tcp/10.0.0.5:7447 (needs the run id and eclipse-zenoh)")
    ap.add_argument("--secret", default=None,
                    help="with --connect: the vehicle's secret, as the run printed it")
    args = ap.parse_args()
    if args.threshold is not None and not args.threshold > 0:
        print("error: --threshold must be positive", file=sys.stderr)
        return 2
    vehicle = int(args.vehicle) if args.vehicle.isdigit() else args.vehicle
    return PdFollower(args.threshold).run(args.run_id, vehicle, args.shoal, args.connect,
                                          args.secret)


if __name__ == "__main__":
    sys.exit(main())
