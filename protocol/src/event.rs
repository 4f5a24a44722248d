//! Events for `events.csv` (docs/design.md §7). The channel core pushes its deliveries, losses and
//! topology events into a `Vec<Event>`; the recorder adds the triggers and the fault windows and
//! writes them all. Fixed-size so the process engine can ship them over iceoryx2 like any other
//! payload.

use zerocopy::{FromBytes, Immutable, IntoBytes, KnownLayout};

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

/// Event kinds, in the order the recorder writes a tick's events.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(u32)]
pub enum EventKind {
    /// A fault's window opens (first tick with t_k ≥ `at_s`); `value` is the fault's value.
    FaultStart = 0,
    /// A fault's window closes (first tick with t_k ≥ `until_s`).
    FaultEnd = 1,
    /// A topology switch; `value` is the number of links up after it.
    Topology = 2,
    /// A draw rejected by the Assumption 1 check; `value` is the attempt (1-based).
    Redraw = 3,
    /// Assumption 1 fails on the effective topology (no draw passed, or a link fault broke it
    /// between switches); `value` is the number of unreachable followers.
    Violation = 4,
    /// A sample copy handed to its receiver (`node`).
    Delivery = 5,
    /// A node sent a sample (the leader's broadcasts included); `value` is ξ² for a follower.
    Trigger = 6,
    /// A sample copy lost on its way to `node`; `detail` says why (`link_down`, `random`,
    /// `receiver_down`).
    Loss = 7,
}

impl EventKind {
    /// Every kind, in discriminant order (which is the write order).
    pub(crate) const ALL: [EventKind; 8] = [
        EventKind::FaultStart,
        EventKind::FaultEnd,
        EventKind::Topology,
        EventKind::Redraw,
        EventKind::Violation,
        EventKind::Delivery,
        EventKind::Trigger,
        EventKind::Loss,
    ];

    /// The `kind` column of `events.csv`.
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::FaultStart => "fault_start",
            EventKind::FaultEnd => "fault_end",
            EventKind::Topology => "topology",
            EventKind::Redraw => "redraw",
            EventKind::Violation => "violation",
            EventKind::Delivery => "delivery",
            EventKind::Trigger => "trigger",
            EventKind::Loss => "loss",
        }
    }

    /// The kind with discriminant `v`; `None` for an unknown code.
    pub(crate) fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.get(v as usize).copied()
    }
}

/// Bytes of free text an event can carry in `detail`.
pub const DETAIL_LEN: usize = 40;

/// One row of `events.csv`. Absent integer fields are −1, absent reals NaN, so the recorder can
/// leave those cells empty.
#[derive(Debug, Clone, Copy, PartialEq, IntoBytes, FromBytes, Immutable, KnownLayout)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("shoal::Event"))]
#[repr(C)]
pub struct Event {
    /// Tick k the event belongs to (t = k·dt).
    pub tick: u64,
    /// An [`EventKind`] as u32.
    pub kind: u32,
    /// The node it concerns: a trigger's sender, a delivery's or loss's receiver, a fault's
    /// target vehicle.
    pub node: i32,
    /// Sending end of the directed link concerned.
    pub from: i32,
    /// Receiving end of the directed link concerned.
    pub to: i32,
    /// Per-sender sequence number of the sample concerned.
    pub seq: i64,
    /// `t_sent` of the sample concerned, s.
    pub sent_t: f64,
    /// Arrival time of a delivered copy, s.
    pub arrival_t: f64,
    /// The kind's number (see the [`EventKind`] variants).
    pub value: f64,
    /// NUL-padded UTF-8, cut on a char boundary (see [`Event::detail`]).
    pub detail: [u8; DETAIL_LEN],
}

impl Event {
    /// An event of `kind` at tick `tick` with every optional field absent.
    pub fn new(tick: u64, kind: EventKind) -> Self {
        Self {
            tick,
            kind: kind as u32,
            node: -1,
            from: -1,
            to: -1,
            seq: -1,
            sent_t: f64::NAN,
            arrival_t: f64::NAN,
            value: f64::NAN,
            detail: [0; DETAIL_LEN],
        }
    }

    /// The decoded `kind`; `None` for an unknown code.
    pub fn kind(&self) -> Option<EventKind> {
        EventKind::from_u32(self.kind)
    }

    /// Set `node`.
    pub fn node(mut self, node: u32) -> Self {
        self.node = node as i32;
        self
    }

    /// Set the directed link `from → to`.
    pub fn link(mut self, from: u32, to: u32) -> Self {
        self.from = from as i32;
        self.to = to as i32;
        self
    }

    /// Set `seq`.
    pub fn seq(mut self, seq: u64) -> Self {
        self.seq = seq as i64;
        self
    }

    /// Set `sent_t`, s.
    pub fn sent(mut self, t: f64) -> Self {
        self.sent_t = t;
        self
    }

    /// Set `arrival_t`, s.
    pub fn arrival(mut self, t: f64) -> Self {
        self.arrival_t = t;
        self
    }

    /// Set `value`.
    pub fn value(mut self, v: f64) -> Self {
        self.value = v;
        self
    }

    /// Set the detail text; longer text is cut at [`DETAIL_LEN`] bytes (on a char boundary).
    pub fn detail(mut self, text: &str) -> Self {
        let mut end = text.len().min(DETAIL_LEN);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.detail = [0; DETAIL_LEN];
        self.detail[..end].copy_from_slice(&text.as_bytes()[..end]);
        self
    }

    /// The detail text up to its first NUL (empty if it is not UTF-8).
    pub fn detail_str(&self) -> &str {
        let end = self
            .detail
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(DETAIL_LEN);
        std::str::from_utf8(&self.detail[..end]).unwrap_or("")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detail_round_trips_and_truncates_on_char_boundary() {
        let e = Event::new(3, EventKind::Loss).detail("link_down");
        assert_eq!(e.detail_str(), "link_down");
        let long = "é".repeat(30); // 60 bytes
        let e = Event::new(0, EventKind::Loss).detail(&long);
        assert_eq!(e.detail_str().len(), 40);
        assert!(e.detail_str().chars().all(|c| c == 'é'));
    }

    #[test]
    fn kinds_round_trip() {
        for k in EventKind::ALL {
            assert_eq!(EventKind::from_u32(k as u32), Some(k));
        }
        assert_eq!(EventKind::from_u32(99), None);
    }
}
