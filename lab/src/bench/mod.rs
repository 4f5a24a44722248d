//! `shoal bench …`: measurements of the machinery under the simulator, each printed as a table or
//! as ONE JSON document, [`BenchDoc`]: `{"bench", "hardware", "settings", "results", "checks",
//! "notes"}`. The envelope, the hardware description ([`Hardware`]), the latency summary
//! ([`Percentiles`]) and the receive `shoal_transport::wait::Waiter` are shared by every bench (`comm`, and the
//! lead's `lockstep` and `channel`).

pub(crate) use shoal_processes::affinity;
pub(crate) use shoal_transport::ipc::monotonic_ns;

pub(crate) mod channel;
pub(crate) mod comm;
pub(crate) mod goals;
pub(crate) mod live;
pub(crate) mod lockstep;
pub(crate) mod plots;
pub(crate) mod swarm;
pub(crate) mod taps;

use hdrhistogram::Histogram;
use serde::Serialize;

pub(crate) use shoal_orchestrator::hardware::Hardware;

/// The JSON document of one `shoal bench <name> --json` run.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct BenchDoc<R: Serialize, S: Serialize = serde_json::Value> {
    /// `"comm"`, `"lockstep"`, `"channel"`, `"live"`.
    pub bench: String,
    pub hardware: Hardware,
    /// How the bench was run (budgets, options, method), bench-specific.
    pub settings: S,
    pub results: Vec<R>,
    /// Derived claims checked on this run's numbers (reported, never asserted).
    pub checks: Vec<Check>,
    /// Free-text remarks: method, skipped cases, cleaned stale resources.
    pub notes: Vec<String>,
}

impl<R: Serialize, S: Serialize> BenchDoc<R, S> {
    /// A document with the hardware of this machine and no checks or notes yet.
    pub(crate) fn new(bench: &str, settings: S, results: Vec<R>) -> Self {
        BenchDoc {
            bench: bench.to_string(),
            hardware: shoal_orchestrator::hardware::detect(),
            settings,
            results,
            checks: Vec::new(),
            notes: Vec::new(),
        }
    }

    /// Pretty JSON (one document).
    pub(crate) fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }
}

/// The median of `v` (0 for none): every bench reports medians over its repeats.
pub(crate) fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    if s.len().is_multiple_of(2) {
        (s[m - 1] + s[m]) / 2.0
    } else {
        s[m]
    }
}

/// The end of every bench table: one line per check (value to `decimals`), the notes, the
/// elapsed time.
pub(crate) fn write_footer(
    s: &mut String,
    checks: &[Check],
    notes: &[String],
    elapsed_s: f64,
    decimals: usize,
) {
    use std::fmt::Write as _;
    for c in checks {
        let _ = writeln!(
            s,
            "check: {} = {:.decimals$} (want {} {}): {} — {}",
            c.name,
            c.value,
            c.op,
            c.limit,
            if c.holds { "holds" } else { "DOES NOT HOLD" },
            c.detail
        );
    }
    for n in notes {
        let _ = writeln!(s, "note: {n}");
    }
    let _ = writeln!(s, "({elapsed_s:.1} s)");
}

/// A claim computed from the results, e.g. "iceoryx2 1 MiB p50 / 64 B p50 ≤ 3".
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Check {
    pub name: String,
    /// The measured value (a ratio, a rate, ...).
    pub value: f64,
    /// `"<="` or `">="`.
    pub op: String,
    pub limit: f64,
    pub holds: bool,
    /// Which rows the value comes from.
    pub detail: String,
}

impl Check {
    pub(crate) fn at_most(name: &str, value: f64, limit: f64, detail: String) -> Self {
        Check {
            name: name.to_string(),
            value,
            op: "<=".into(),
            limit,
            holds: value <= limit,
            detail,
        }
    }

    pub(crate) fn at_least(name: &str, value: f64, limit: f64, detail: String) -> Self {
        Check {
            name: name.to_string(),
            value,
            op: ">=".into(),
            limit,
            holds: value >= limit,
            detail,
        }
    }
}

/// p50/p90/p99/p99.9/max/mean of a histogram of nanoseconds, in microseconds. Guaranteed
/// ordered: p50 ≤ p90 ≤ p99 ≤ p999 ≤ max.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub(crate) struct Percentiles {
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
    /// Number of recorded values.
    pub samples: u64,
}

impl Percentiles {
    pub(crate) fn from_ns(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Percentiles::default();
        }
        let us = |ns: u64| ns as f64 / 1000.0;
        // Read as measured, never clamped into order: the tests' ordering checks must be able
        // to catch a mis-wired field.
        let p50 = h.value_at_quantile(0.50);
        let p90 = h.value_at_quantile(0.90);
        let p99 = h.value_at_quantile(0.99);
        let p999 = h.value_at_quantile(0.999);
        let max = h.max();
        Percentiles {
            p50_us: us(p50),
            p90_us: us(p90),
            p99_us: us(p99),
            p999_us: us(p999),
            max_us: us(max),
            mean_us: h.mean() / 1000.0,
            samples: h.len(),
        }
    }
}

/// A histogram for latencies in ns: 1 ns .. 100 s, 3 significant digits.
pub(crate) fn ns_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("static histogram bounds are valid")
}

/// "64 B", "1 KiB", "64 KiB", "1 MiB", or the exact byte count.
pub(crate) fn human_bytes(n: usize) -> String {
    if n >= 1 << 20 && n.is_multiple_of(1 << 20) {
        format!("{} MiB", n >> 20)
    } else if n >= 1 << 10 && n.is_multiple_of(1 << 10) {
        format!("{} KiB", n >> 10)
    } else {
        format!("{n} B")
    }
}

/// The two checks of a bench that runs the same scenario with and without something attached
/// (`shoal bench live`, `shoal bench taps`): the attached row keeps at least 0.9 of the speed,
/// and traces the same run; the names say which rows.
pub(crate) fn attached_checks(
    speed_name: &str,
    trace_name: &str,
    ratio: f64,
    ticks_per_s: f64,
    repeats: usize,
    same_trace: bool,
    digest: &str,
) -> [Check; 2] {
    [
        goals::ATTACHED_RATIO.check(
            speed_name,
            ratio,
            format!(
                "{ticks_per_s:.0} vs {:.0} ticks/s, median of {repeats}",
                ticks_per_s / ratio.max(1e-12)
            ),
        ),
        Check::at_least(
            trace_name,
            if same_trace { 1.0 } else { 0.0 },
            1.0,
            format!("digest {}", &digest[..digest.len().min(16)]),
        ),
    ]
}

#[cfg(test)]
mod percentile_tests {
    use super::*;

    #[test]
    fn percentiles_are_read_at_their_quantiles_in_microseconds() {
        // 1 µs, 2 µs, … 1000 µs, once each: the q-quantile is q × 1000 µs.
        let mut h = ns_histogram();
        for us in 1..=1000u64 {
            h.record(us * 1000).expect("in range");
        }
        let p = Percentiles::from_ns(&h);
        // The histogram keeps 3 significant digits: each figure within 0.1 % of the exact one.
        let near = |got: f64, want: f64| (got - want).abs() <= want * 1e-3;
        assert!(near(p.p50_us, 500.0), "{p:?}");
        assert!(near(p.p90_us, 900.0), "{p:?}");
        assert!(near(p.p99_us, 990.0), "{p:?}");
        assert!(near(p.p999_us, 999.0), "{p:?}");
        assert!(near(p.max_us, 1000.0), "{p:?}");
        assert!(near(p.mean_us, 500.5), "{p:?}");
        assert_eq!(p.samples, 1000);
        assert_eq!(Percentiles::from_ns(&ns_histogram()).samples, 0);
    }
}
