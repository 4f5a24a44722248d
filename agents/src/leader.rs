//! The leader node (id 0): a kinematic reference that broadcasts (η₀, η̇₀, η̈₀, t) every
//! `leader.period_s` from t = 0 through the channel like any node (docs/design.md §4.4, §5.14).

use shoal_protocol::{Hold, LeaderEstimate, StateSample};

use crate::reference::LeaderReference;

/// The leader's agent: its reference and the sequence number of its next broadcast.
pub(crate) struct LeaderAgent {
    reference: LeaderReference,
    dt: f64,
    /// P_L ≥ 1: broadcast when k mod P_L = 0.
    period_ticks: u64,
    seq: u64,
}

impl LeaderAgent {
    /// A leader that broadcasts every `period_ticks` ticks (0 is taken as 1), first at k = 0.
    pub(crate) fn new(reference: LeaderReference, dt: f64, period_ticks: u64) -> Self {
        Self {
            reference,
            dt,
            period_ticks: period_ticks.max(1),
            seq: 0,
        }
    }

    /// The broadcast of tick k, if one is due. The sample carries the leader's exact reference as
    /// its own leader estimate, so relaying followers forward it unchanged.
    pub(crate) fn step(&mut self, k: u64) -> Option<StateSample> {
        if !k.is_multiple_of(self.period_ticks) {
            return None;
        }
        let t = shoal_protocol::time::tick_time(k, self.dt);
        let s = self.reference.state(t);
        let sample = StateSample {
            sender: 0,
            hold: Hold::Formation as u32,
            seq: self.seq,
            t_sent: t,
            eta: s.eta,
            eta_dot: s.eta_dot,
            leader: LeaderEstimate {
                t_origin: t,
                eta: s.eta,
                eta_dot: s.eta_dot,
                eta_ddot: s.eta_ddot,
                valid: 1,
                _pad: 0,
            },
        };
        self.seq += 1;
        Some(sample)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::LeaderPath;

    #[test]
    fn the_leader_broadcasts_every_period_with_the_next_sequence_number() {
        let path = LeaderPath::Line {
            speed_mps: 2.0,
            heading_rad: 0.0,
            start_ned_m: [0.0; 3],
        };
        let mut leader = LeaderAgent::new(LeaderReference::new(path), 0.01, 3);
        let sent: Vec<(u64, u64, f64)> = (0..10)
            .filter_map(|k| leader.step(k).map(|s| (k, s.seq, s.eta[0])))
            .collect();
        // k = 0, 3, 6, 9 at 2 m/s: x = 0, 0.06, 0.12, 0.18 m.
        let ks: Vec<(u64, u64)> = sent.iter().map(|(k, q, _)| (*k, *q)).collect();
        assert_eq!(ks, [(0, 0), (3, 1), (6, 2), (9, 3)]);
        for (k, _, x) in sent {
            assert!((x - 2.0 * k as f64 * 0.01).abs() < 1e-12, "k {k}: x {x}");
        }
    }
}
