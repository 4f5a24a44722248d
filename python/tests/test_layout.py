"""The byte layout of every `ctypes` mirror in `shoal.protocol`, pinned to the numbers of
docs/protocol.md §4 and `protocol/tests/layout.rs` (the Rust side pins the same numbers with
`size_of`, `align_of` and `offset_of!`). A mirror whose field moved would read garbage from the
shared memory without any error from iceoryx2, which only compares size and alignment: this
test is what catches it.

    python3 -m unittest discover python/tests      (needs no iceoryx2 bindings)

Python spells the Rust field `from` as `from_` (a keyword).
"""

import ctypes
import os
import re
import sys
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from shoal import protocol as p  # noqa: E402


def offsets(t: type) -> dict:
    """Every field's offset in `t`."""
    return {name: getattr(t, name).offset for name, _ in t._fields_}


class Layout(unittest.TestCase):
    def pin(self, t: type, size: int, fields: dict, align: int = 8) -> None:
        """Size, alignment and the offset of every field of `t` (no field left out)."""
        self.assertEqual(ctypes.sizeof(t), size, f"size of {t.__name__}")
        self.assertEqual(ctypes.alignment(t), align, f"alignment of {t.__name__}")
        self.assertEqual(offsets(t), fields, f"field offsets of {t.__name__}")

    def test_the_sample_payloads_keep_their_layout(self) -> None:
        self.pin(p.LeaderEstimate, 160, dict(
            t_origin=0, eta=8, eta_dot=56, eta_ddot=104, valid=152, _pad=156))
        self.pin(p.StateSample, 280, dict(
            sender=0, hold=4, seq=8, t_sent=16, eta=24, eta_dot=72, leader=120))
        self.pin(p.Delivery, 296, dict(to=0, from_=4, arrival_t=8, sample=16))
        self.pin(p.SampleMsg, 296, dict(tick=0, sender=8, triggered=12, sample=16))

    def test_the_state_and_command_payloads_keep_their_layout(self) -> None:
        self.pin(p.VehicleState, 104, dict(id=0, dof=4, eta=8, nu=56))
        self.pin(p.AgentTelemetry, 144, dict(
            kind=0, triggered=4, sample_seq=8, sigma=16, xi_sq=24, s_norm=32, w_hat_norm=40,
            lambda_hat=48, bhat=96))
        self.pin(p.Command, 208, dict(tick=0, id=8, compute_ns=12, tau=16, telemetry=64))
        self.pin(p.VehicleRecord, 344, dict(state=0, tau=104, tau_act=152, telemetry=200))
        self.assertEqual(p.DETAIL_LEN, 40)
        self.pin(p.Event, 96, dict(
            tick=0, kind=8, node=12, from_=16, to=20, seq=24, sent_t=32, arrival_t=40,
            value=48, detail=56))

    def test_the_lockstep_payloads_keep_their_layout(self) -> None:
        self.pin(p.Grant, 16, dict(through=0, live_faults=8))
        self.pin(p.TickHeader, 24, dict(tick=0, t_ns=8, compute_ns=16))
        self.pin(p.Ready, 56, dict(
            role=0, id=4, pid=8, phase=12, rescued=16, channel_digest=24))
        self.pin(p.ParkWord, 8, dict(tick=0))
        self.assertEqual(p.LIVE_FAULT_BYTES, 512)
        self.pin(p.LiveFaultMsg, 16 + 512, dict(seq=0, len=8, _pad=12, bytes=16))
        self.assertEqual(p.INJECT_TEXT_BYTES, 4096)
        self.pin(p.InjectRequest, 8 + 4096, dict(len=0, _pad=4, text=8), align=4)
        self.assertEqual(p.INJECT_REPLY_BYTES, 1024)
        self.pin(p.InjectReply, 16 + 1024, dict(accepted=0, len=4, tick=8, message=16))

    def test_the_join_payloads_keep_their_layout(self) -> None:
        self.assertEqual((p.JOIN_NAME_BYTES, p.JOIN_MESSAGE_BYTES), (48, 256))
        self.assertEqual((p.MAX_JOIN_OFFSETS, p.MAX_JOIN_STEPS), (512, 128))
        self.pin(p.JoinRequest, 64, dict(
            protocol_version=0, pid=4, vehicle_id=8, name_len=12, name=16), align=4)
        self.pin(p.FormationSlot, 32, dict(id=0, _pad=4, offset_ned_m=8))
        self.pin(p.TauStep, 56, dict(tick=0, tau=8))
        self.pin(p.FollowerConfig, 384, dict(
            offset_ned_m=0, reference=24, consensus=28, crab=32, feedforward=36, hold=40,
            trigger_rule=44, has_tau_max=48, tau_max_len=52, neighbor_timeout_s=56,
            consensus_bound_m=64, heartbeat_s=72, nominal_model_error=80, k=88, k_s=96,
            k_r=104, epsilon=112, gamma_w=120, sigma_w=128, gamma_lambda=136,
            sigma_lambda=144, lambda_min=152, lambda_deadzone=160, rbf_neurons=168,
            rbf_width=176, trigger_alpha=184, trigger_beta=192, trigger_gamma=200,
            trigger_sigma0=208, trigger_sigma_min=216, trigger_threshold=224,
            trigger_period_ticks=232, tau_max=240, trigger_weights=288))
        self.assertEqual(p.MAX_JOIN_POINTS, 64)
        self.pin(p.LeaderPath, 1128, dict(
            kind=0, points_len=4, speed_mps=8, amplitude_m=16, omega_radps=24, heading_rad=32,
            radius_m=40, phase_rad=48, turn_radius_m=56, start_ned_m=64, center_ned_m=88,
            points_ned_m=104))
        self.pin(p.JoinReply, 25520, dict(
            status=0, protocol_version=4, message_len=8, orchestrator_pid=12, message=16,
            vehicle_id=272, dof=276, agent_kind=280, vehicle_slot=284, sends_samples=288,
            receives=292, offsets_len=296, schedule_len=300, start_tick=304, stop_tick=312,
            ticks=320, dt=328, tick_timeout_s=336, initial_state=344, follower=448,
            offsets=832, schedule=17216, leader_path=24384, leader_period_s=25512))

    def test_every_pin_of_the_rust_layout_test_holds_for_the_mirror(self) -> None:
        # The pins above are typed in by hand; this reads the Rust test's own `pin!` lines, so a
        # layout changed on the Rust side without the mirror fails here too.
        rust = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                            "protocol", "tests", "layout.rs")
        if not os.path.exists(rust):
            self.skipTest("not in a Shoal checkout (protocol/tests/layout.rs is missing)")
        with open(rust, encoding="utf-8") as f:
            text = f.read()
        pins = re.findall(r"pin!\(\s*(\w+)\s*,\s*size\s+([0-9+ ]+?)\s*,\s*(.*?)\);", text, re.S)
        self.assertGreaterEqual(len(pins), 22, "pin! lines found in layout.rs")
        mirrors = {t.__name__: t for t in p.ALL_PAYLOADS}
        mirrors["FollowerConfigWire"] = p.FollowerConfig
        mirrors["LeaderPathWire"] = p.LeaderPath
        for name, size, rest in pins:
            t = mirrors[name]
            align, fields = 8, {}
            for item in (x.strip() for x in rest.split(",")):
                if item.startswith("align"):
                    align = int(item.split()[1])
                elif "@" in item:
                    field, off = (x.strip() for x in item.split("@"))
                    fields["from_" if field == "from" else field] = int(off)
            self.assertEqual(ctypes.sizeof(t), sum(int(x) for x in size.split("+")), name)
            self.assertEqual(ctypes.alignment(t), align, name)
            self.assertEqual(offsets(t), fields, name)
        self.assertEqual({mirrors[name] for name, _, _ in pins}, set(p.ALL_PAYLOADS),
                         "every mirror is pinned on the Rust side")

    def test_every_mirror_names_its_rust_type(self) -> None:
        names = {t: t.type_name() for t in p.ALL_PAYLOADS}
        for t, name in names.items():
            expected = "shoal::FollowerConfig" if t is p.FollowerConfig else f"shoal::{t.__name__}"
            self.assertEqual(name, expected)
        self.assertEqual(len(set(names.values())), len(names))

    def test_the_constants_are_the_rust_ones(self) -> None:
        self.assertEqual(p.PROTOCOL_VERSION, 1)
        self.assertEqual(p.NOT_PARKED, 0xFFFF_FFFF_FFFF_FFFF)
        self.assertEqual((p.READY_PLANT, p.READY_CHANNEL, p.READY_AGENT), (0, 1, 2))
        self.assertEqual((p.PHASE_READY, p.PHASE_DONE), (0, 1))
        self.assertEqual((p.JOIN_REFUSED, p.JOIN_ACCEPTED), (0, 1))
        self.assertEqual((p.AGENT_DAFTC, p.AGENT_OPEN_LOOP), (1, 2))

    def test_text_fields_round_trip_and_are_cut_on_a_character_boundary(self) -> None:
        r = p.JoinRequest.new(pid=42, name="USV 2")
        self.assertEqual((r.protocol_version, r.pid, r.vehicle_id), (1, 42, 0))
        self.assertEqual(p.get_text(r.name, r.name_len), "USV 2")
        long = "é" * 30  # 60 bytes: 24 characters (48 bytes) fit
        r = p.JoinRequest.new(pid=1, name=long)
        self.assertEqual(r.name_len, 48)
        self.assertEqual(p.get_text(r.name, r.name_len), "é" * 24)


if __name__ == "__main__":
    unittest.main()
