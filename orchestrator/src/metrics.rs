//! `metrics.json` (docs/design.md §7): the Table-2 figures of every follower, the fault figures and the
//! communication counters, plus the trace digest that makes two runs comparable bit for bit.

use serde::{Deserialize, Serialize};

pub(crate) use crate::hardware::Hardware;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FollowerMetrics {
    pub id: u32,
    pub name: String,
    pub kind: String,
    /// Over the metrics window, of the true error ‖p_i − p₀ − h_i‖.
    pub rmse_m: Option<f64>,
    pub mae_m: Option<f64>,
    pub max_error_m: Option<f64>,
    /// Over the whole run, t = 0 included.
    pub triggers: u64,
    /// duration / triggers (the paper's definition).
    pub mean_trigger_interval_s: Option<f64>,
    pub min_trigger_interval_s: Option<f64>,
    /// Copies of this follower's samples lost on the way.
    pub samples_lost: u64,
    pub lambda_hat_final: Vec<f64>,
    pub bhat_final: Vec<f64>,
    /// max |τ| per channel over the run.
    pub tau_peak: Vec<f64>,
    /// max |b̂| per channel over the run (0 before the first controller tick).
    #[serde(default)]
    pub bhat_peak: Vec<f64>,
    /// Per channel, the time the command spent at its `tau_max` (|τ_i| ≥ tau_max_i), s; None
    /// without limits.
    #[serde(default)]
    pub saturated_s: Option<Vec<f64>>,
    pub crashed_at_s: Option<f64>,
}

/// A channel a follower's slot on the leader's path needs more of than the vehicle's limit
/// gives (`checks::feasibility`, before the run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shortfall {
    pub vehicle: u32,
    pub name: String,
    pub channel: String,
    /// The largest command the motion on the slot needs from the channel, N or N·m: |τ| where
    /// the channel is healthy; |τ − b|/λ under an actuator fault (what must be commanded so that
    /// λ·τ + b gives the need).
    pub needed: f64,
    /// The vehicle's `tau_max` of the channel.
    pub limit: f64,
    /// When the need peaks, s.
    pub at_s: f64,
    /// The first instant the need exceeds what the channel gives, s (a fault's start when a
    /// fault makes the difference).
    pub first_s: f64,
    /// The share of the run during which the need exceeds the limit.
    pub share: f64,
    /// The channel's velocity through the water at the peak (u_r, v_r, w_r in m/s; p, q, r in
    /// rad/s): the speed, turn rate or depth rate the path asks for.
    pub motion: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultMetrics {
    pub at_s: f64,
    pub until_s: Option<f64>,
    /// The vehicle id, for actuator and agent faults.
    pub target: Option<u32>,
    /// `from->to` or a class, for link faults.
    pub link: Option<String>,
    pub kind: String,
    pub channel: Option<String>,
    pub value: Option<f64>,
    /// Max true error of the target (the worst follower's for a fault without a target) in
    /// [at, at + 50 s].
    pub peak_error_m: Option<f64>,
    /// The error the formation shows without this fault: the larger of the same signal's peak
    /// over [at − 50, at) and the peak, over [at, at + 50], of the followers of the target's
    /// kind that no fault touches in that time.
    #[serde(default)]
    pub noise_m: Option<f64>,
    /// Whether the peak exceeds 1.5 × `noise_m`; `false` reads "no measurable response".
    #[serde(default)]
    pub response: Option<bool>,
    /// Mean b̂ of the channel over the last 10 s of the fault's active window (which ends at
    /// `until_s` or 50 s after `at`, whichever is first) minus over [at − 10, at).
    pub bhat_shift: Option<f64>,
    /// λ̂ of the channel at the last tick the fault is active.
    pub lambda_hat_after: Option<f64>,
    /// For a measurable response: from the peak on, the first time the error is back below
    /// `noise_m` and stays there for 10 s, minus `at`.
    pub recovery_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Communication {
    pub follower_triggers: u64,
    pub leader_samples_sent: u64,
    pub deliveries: u64,
    pub lost: u64,
    pub periodic_baseline: u64,
    pub reduction: Option<f64>,
    pub topology_switches: u64,
    pub topology_redraws: u64,
    pub assumption1_violations: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub schema: u32,
    /// Whether every tick ran and the final states were recorded.
    #[serde(default = "yes")]
    pub complete: bool,
    /// The simulated time of the last state recorded (the duration when complete), s.
    #[serde(default)]
    pub t_reached_s: f64,
    /// Why the run ended early (a signal, a dead process, a divergence, a full disk).
    #[serde(default)]
    pub stopped: Option<String>,
    pub run_id: String,
    pub shoal_version: String,
    pub git: String,
    pub hardware: Hardware,
    pub scenario: String,
    pub engine: String,
    pub seed: u64,
    pub dt_s: f64,
    pub duration_s: f64,
    pub ticks: u64,
    pub wall_s: f64,
    /// None for a run that stopped early.
    pub startup_s: Option<f64>,
    pub window_s: [f64; 2],
    pub followers: Vec<FollowerMetrics>,
    pub faults: Vec<FaultMetrics>,
    pub communication: Communication,
    /// Process engine only: the waits that ended on the 100 ms safety net rather than on a
    /// wake-up (lost wake-ups), as every process reported them when done.
    #[serde(default)]
    pub wakeups: Option<Wakeups>,
    /// What the run's options changed and what looked implausible (`checks`), before the run
    /// and after it.
    #[serde(default)]
    pub notes: Vec<String>,
    /// The feasibility verdict: every channel whose limit the leader's path exceeds.
    #[serde(default)]
    pub feasibility: Vec<Shortfall>,
    pub trace_digest: String,
    /// SHA-256 of every delivery (tick, link, arrival, the whole sample) and every loss of the
    /// channel (`shoal_channel::digest`); absent when the channel did not report it.
    #[serde(default)]
    pub channel_digest: Option<String>,
}

/// Lost wake-ups of a process-engine run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Wakeups {
    /// Their sum over every process.
    pub rescued: u64,
    /// How many processes reported (plant, channel and every agent process).
    pub processes_reporting: usize,
    /// Per process.
    pub by_process: std::collections::BTreeMap<String, u64>,
}

fn yes() -> bool {
    true
}

/// Running sums of an error signal over a window.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct ErrorStats {
    pub n: u64,
    pub sum: f64,
    pub sum_sq: f64,
    pub max: f64,
}

impl ErrorStats {
    pub(crate) fn add(&mut self, e: f64) {
        self.n += 1;
        self.sum += e;
        self.sum_sq += e * e;
        self.max = self.max.max(e);
    }

    pub(crate) fn rmse(&self) -> Option<f64> {
        (self.n > 0).then(|| (self.sum_sq / self.n as f64).sqrt())
    }

    pub(crate) fn mae(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / self.n as f64)
    }

    pub(crate) fn max(&self) -> Option<f64> {
        (self.n > 0).then_some(self.max)
    }
}

#[cfg(test)]
mod tests {
    use super::{ErrorStats, Metrics};

    #[test]
    fn a_metrics_json_from_before_the_completeness_fields_reads_as_a_complete_run() {
        // Written before `complete` and `t_reached_s` existed, when only finished runs wrote one.
        let old = r#"{
            "schema": 2, "run_id": "r", "shoal_version": "0.1.0", "git": "g",
            "hardware": {"cpu": "c", "cores": 2, "usable_cores": 2, "kernel": "k",
                         "virtualized": false, "hypervisor": null, "memory_gib": null},
            "scenario": "s", "engine": "inline", "seed": 1, "dt_s": 0.01, "duration_s": 1.0,
            "ticks": 100, "wall_s": 0.1, "startup_s": 0.0, "window_s": [0.0, 1.0],
            "followers": [], "faults": [],
            "communication": {"follower_triggers": 0, "leader_samples_sent": 0, "deliveries": 0,
                              "lost": 0, "periodic_baseline": 0, "reduction": null,
                              "topology_switches": 0, "topology_redraws": 0,
                              "assumption1_violations": 0},
            "trace_digest": "d"
        }"#;
        let m: Metrics = serde_json::from_str(old).expect("an old metrics.json parses");
        assert!(m.complete);
        assert_eq!(
            (m.t_reached_s, m.stopped, m.channel_digest),
            (0.0, None, None)
        );
    }

    #[test]
    fn error_statistics_are_the_hand_computed_ones() {
        let mut s = ErrorStats::default();
        assert_eq!((s.rmse(), s.mae(), s.max()), (None, None, None));
        for e in [3.0, 4.0, 0.0, 1.0] {
            s.add(e);
        }
        // RMSE = √((9 + 16 + 0 + 1)/4) = √6.5, MAE = 8/4 = 2, peak 4.
        assert_eq!(s.rmse(), Some(6.5f64.sqrt()));
        assert_eq!(s.mae(), Some(2.0));
        assert_eq!(s.max(), Some(4.0));
        assert_eq!(s.n, 4);
    }
}
