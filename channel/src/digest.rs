//! The channel digest: SHA-256 over everything the channel hands out or drops, in the order the
//! core produces it (a tick's deliveries in (receiver, sender, seq) order, then its losses in
//! send order). A delivery contributes its tick, link, arrival time and the whole sample (every
//! field, little-endian); a loss its tick, link, sample identity and reason. Two runs whose
//! channels delivered different copies, at different ticks or with different payloads, give
//! different digests even where the states (the trace digest) happen to agree.

use sha2::{Digest, Sha256};
use shoal_protocol::wire::{Delivery, StateSample};

/// Why a copy was dropped, as hashed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LossReason {
    LinkDown = 1,
    Random = 2,
    ReceiverDown = 3,
}

/// The running digest of a channel core.
#[derive(Debug, Clone, Default)]
pub(crate) struct ChannelDigest {
    sha: Sha256,
}

/// Bytes of one sample as hashed: 4 + 4 + 8 + 8 + 12·8 + (8 + 18·8 + 4 + 4).
const SAMPLE_BYTES: usize = 24 + 96 + 160;

fn sample_bytes(s: &StateSample, out: &mut [u8; SAMPLE_BYTES]) {
    let mut n = 0;
    let mut put = |b: &[u8]| {
        out[n..n + b.len()].copy_from_slice(b);
        n += b.len();
    };
    put(&s.sender.to_le_bytes());
    put(&s.hold.to_le_bytes());
    put(&s.seq.to_le_bytes());
    put(&s.t_sent.to_le_bytes());
    for v in s.eta.iter().chain(&s.eta_dot) {
        put(&v.to_le_bytes());
    }
    let l = &s.leader;
    put(&l.t_origin.to_le_bytes());
    for v in l.eta.iter().chain(&l.eta_dot).chain(&l.eta_ddot) {
        put(&v.to_le_bytes());
    }
    put(&l.valid.to_le_bytes());
    put(&l._pad.to_le_bytes());
}

impl ChannelDigest {
    /// A copy handed to its receiver at tick k.
    pub(crate) fn delivery(&mut self, k: u64, d: &Delivery) {
        let mut head = [0u8; 1 + 8 + 4 + 4 + 8];
        head[0] = b'D';
        head[1..9].copy_from_slice(&k.to_le_bytes());
        head[9..13].copy_from_slice(&d.from.to_le_bytes());
        head[13..17].copy_from_slice(&d.to.to_le_bytes());
        head[17..25].copy_from_slice(&d.arrival_t.to_le_bytes());
        let mut body = [0u8; SAMPLE_BYTES];
        sample_bytes(&d.sample, &mut body);
        self.sha.update(head);
        self.sha.update(body);
    }

    /// A copy of `s` on from → to dropped at tick k.
    pub(crate) fn loss(&mut self, k: u64, from: u32, to: u32, s: &StateSample, why: LossReason) {
        let mut b = [0u8; 1 + 8 + 4 + 4 + 4 + 8 + 8 + 1];
        b[0] = b'L';
        b[1..9].copy_from_slice(&k.to_le_bytes());
        b[9..13].copy_from_slice(&from.to_le_bytes());
        b[13..17].copy_from_slice(&to.to_le_bytes());
        b[17..21].copy_from_slice(&s.sender.to_le_bytes());
        b[21..29].copy_from_slice(&s.seq.to_le_bytes());
        b[29..37].copy_from_slice(&s.t_sent.to_le_bytes());
        b[37] = why as u8;
        self.sha.update(b);
    }

    /// The digest so far.
    pub(crate) fn bytes(&self) -> [u8; 32] {
        self.sha.clone().finalize().into()
    }
}

/// Lowercase hex of a digest.
pub fn hex(bytes: &[u8; 32]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_protocol::wire::LeaderEstimate;

    fn sample(x: f64) -> StateSample {
        StateSample {
            sender: 1,
            hold: 2,
            seq: 7,
            t_sent: 1.5,
            eta: [x, 0.0, 0.0, 0.0, 0.0, 0.1],
            eta_dot: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            leader: LeaderEstimate::NONE,
        }
    }

    fn delivered(d: &Delivery) -> [u8; 32] {
        let mut g = ChannelDigest::default();
        g.delivery(3, d);
        g.bytes()
    }

    #[test]
    fn the_payload_the_link_and_the_tick_all_enter() {
        let d = Delivery {
            to: 2,
            from: 1,
            arrival_t: 1.8,
            sample: sample(10.0),
        };
        let base = delivered(&d);
        assert_ne!(base, ChannelDigest::default().bytes(), "a delivery counts");
        let other_payload = Delivery {
            sample: sample(10.000001),
            ..d
        };
        assert_ne!(base, delivered(&other_payload), "the payload enters");
        assert_ne!(
            base,
            delivered(&Delivery { to: 3, ..d }),
            "the receiver enters"
        );
        assert_ne!(
            base,
            delivered(&Delivery {
                arrival_t: 1.9,
                ..d
            }),
            "the arrival enters"
        );
        let mut later = ChannelDigest::default();
        later.delivery(4, &d);
        assert_ne!(base, later.bytes(), "the tick enters");
        assert_eq!(base, delivered(&d), "and nothing else");
    }

    #[test]
    fn losses_enter_with_their_reason() {
        let s = sample(1.0);
        let lost = |why| {
            let mut g = ChannelDigest::default();
            g.loss(3, 1, 2, &s, why);
            g.bytes()
        };
        assert_ne!(lost(LossReason::LinkDown), ChannelDigest::default().bytes());
        assert_ne!(lost(LossReason::LinkDown), lost(LossReason::Random));
        assert_ne!(lost(LossReason::Random), lost(LossReason::ReceiverDown));
    }
}
