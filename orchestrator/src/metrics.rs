//! `metrics.json` (docs/design.md §7): the Table-2 figures of every follower, the fault figures and the
//! communication counters, plus the trace digest that makes two runs comparable bit for bit.

use serde::{Deserialize, Serialize};

pub(crate) use crate::hardware::Hardware;

/// A daftc follower's column of Table 2 and its final estimates (`followers` of metrics.json).
/// The per-channel vectors are in the vehicle's native channel order (USV: surge, sway, yaw;
/// AUV: surge, sway, heave, roll, pitch, yaw).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FollowerMetrics {
    /// The vehicle's id (1 … N).
    pub id: u32,
    /// The vehicle's name in the scenario.
    pub name: String,
    /// `usv` or `auv`.
    pub kind: String,
    /// RMSE over the metrics window of the true error ‖p_i − p₀ − h_i‖, m; `None` when the window
    /// holds no tick.
    pub rmse_m: Option<f64>,
    /// Mean of the same error over the window, m.
    pub mae_m: Option<f64>,
    /// Largest value of the same error over the window, m.
    pub max_error_m: Option<f64>,
    /// Samples the follower sent over the whole run, t = 0 included.
    pub triggers: u64,
    /// duration / triggers (the paper's definition), s.
    pub mean_trigger_interval_s: Option<f64>,
    /// The shortest time between two consecutive samples, s; `None` below two samples.
    pub min_trigger_interval_s: Option<f64>,
    /// Copies of this follower's samples lost on the way.
    pub samples_lost: u64,
    /// λ̂ per channel at the last tick recorded.
    pub lambda_hat_final: Vec<f64>,
    /// b̂ per channel at the last tick recorded, N or N·m.
    pub bhat_final: Vec<f64>,
    /// max |τ| per channel over the run, N or N·m.
    pub tau_peak: Vec<f64>,
    /// max |b̂| per channel over the run (0 before the first controller tick), N or N·m.
    #[serde(default)]
    pub bhat_peak: Vec<f64>,
    /// Per channel, the time the command spent at its `tau_max` (|τ_i| ≥ tau_max_i), s; None
    /// without limits.
    #[serde(default)]
    pub saturated_s: Option<Vec<f64>>,
    /// When an `agent_crash` fault of the scenario kills its agent, s.
    pub crashed_at_s: Option<f64>,
}

/// A channel a follower's slot on the leader's path needs more of than the vehicle's limit
/// gives (`checks::feasibility`, before the run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shortfall {
    /// The vehicle's id.
    pub vehicle: u32,
    /// The vehicle's name.
    pub name: String,
    /// The channel's TOML name (`surge` … `yaw`).
    pub channel: String,
    /// The largest command the motion on the slot needs from the channel, N or N·m: |τ| where
    /// the channel is healthy; |τ − b|/λ under an actuator fault (what must be commanded so that
    /// λ·τ + b gives the need).
    pub needed: f64,
    /// The vehicle's `tau_max` of the channel, N or N·m.
    pub limit: f64,
    /// When the need peaks, s.
    pub at_s: f64,
    /// The first instant the need exceeds what the channel gives, s (a fault's start when a
    /// fault makes the difference).
    pub first_s: f64,
    /// The share of the run during which the need exceeds the limit, in [0, 1].
    pub share: f64,
    /// The channel's velocity through the water at the peak (u_r, v_r, w_r in m/s; p, q, r in
    /// rad/s): the speed, turn rate or depth rate the path asks for.
    pub motion: f64,
}

/// What a fault that fired did to the formation (`faults` of metrics.json, docs/faults.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultMetrics {
    /// When it started (its first tick), s.
    pub at_s: f64,
    /// When it was cleared, s; `None` when it lasts to the end.
    pub until_s: Option<f64>,
    /// The vehicle id, for actuator and agent faults.
    pub target: Option<u32>,
    /// `from->to` or a class, for link faults.
    pub link: Option<String>,
    /// The fault's `kind` in the scenario (`effectiveness`, `bias`, `link_down`, …).
    pub kind: String,
    /// The actuator channel's name, for actuator faults.
    pub channel: Option<String>,
    /// The fault's `value` (λ, or b in N or N·m), where it has one.
    pub value: Option<f64>,
    /// Max true error of the target (the worst follower's for a fault without a target) in
    /// [at, at + 50 s], m.
    pub peak_error_m: Option<f64>,
    /// The error the formation shows without this fault: the larger of the same signal's peak
    /// over [at − 50, at) and the peak, over [at, at + 50], of the followers of the target's
    /// kind that no fault touches in that time, m.
    #[serde(default)]
    pub noise_m: Option<f64>,
    /// Whether the peak exceeds 1.5 × `noise_m`; `false` reads "no measurable response".
    #[serde(default)]
    pub response: Option<bool>,
    /// Mean b̂ of the channel over the last 10 s of the fault's active window (which ends at
    /// `until_s` or 50 s after `at`, whichever is first) minus over [at − 10, at), N or N·m.
    pub bhat_shift: Option<f64>,
    /// λ̂ of the channel at the last tick the fault is active.
    pub lambda_hat_after: Option<f64>,
    /// For a measurable response: from the peak on, the first time the error is back below
    /// `noise_m` and stays there for 10 s, minus `at`, s.
    pub recovery_s: Option<f64>,
}

/// The communication block of metrics.json: what the event trigger saved and what the channel
/// did, counted over the whole run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Communication {
    /// Samples the daftc followers sent, t = 0 included.
    pub follower_triggers: u64,
    /// The leader's broadcasts.
    pub leader_samples_sent: u64,
    /// Sample copies delivered over a link (one sample reaches several receivers).
    pub deliveries: u64,
    /// Sample copies lost (link down, random loss, receiver down).
    pub lost: u64,
    /// The samples 10 Hz periodic broadcasting would have sent: followers × duration / 0.1 s.
    pub periodic_baseline: u64,
    /// 1 − follower_triggers / periodic_baseline; `None` without followers.
    pub reduction: Option<f64>,
    /// Topology redraws that took effect (one every `topology.switch_period_s`).
    pub topology_switches: u64,
    /// Draws rejected because they left a follower unreachable from the leader (Assumption 1).
    pub topology_redraws: u64,
    /// Times a follower was left unreachable from the leader: a switch at which no draw of 100
    /// reached every follower (the previous topology is kept), or a link fault that cut one off.
    pub assumption1_violations: u64,
}

/// `metrics.json`: what a run found, and what it ran on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// The file's layout version (3).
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
    /// The run's id (8 hex digits; the process engine's iceoryx2 prefix).
    pub run_id: String,
    /// The shoal crate's version.
    pub shoal_version: String,
    /// The commit the binary was built from (`git describe --always --dirty`).
    pub git: String,
    /// The machine the run ran on.
    pub hardware: Hardware,
    /// The scenario's `name`.
    pub scenario: String,
    /// `inline` or `processes`.
    pub engine: String,
    /// The scenario's `seed` (after `--seed`).
    pub seed: u64,
    /// The tick, s.
    pub dt_s: f64,
    /// The run's length as scenario and `--duration` set it, s.
    pub duration_s: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Wall time of the tick loop, s.
    pub wall_s: f64,
    /// Wall time before the first tick (building the cores, starting the processes), s; None
    /// for a run that stopped early.
    pub startup_s: Option<f64>,
    /// The metrics window [start, end], s.
    pub window_s: [f64; 2],
    /// Every daftc follower's figures, by id.
    pub followers: Vec<FollowerMetrics>,
    /// Every fault that fired, in the scenario's order.
    pub faults: Vec<FaultMetrics>,
    /// The trigger's and the channel's counters.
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
    /// SHA-256 (hex) over, for every tick and every vehicle in id order (the leader's 6-DOF
    /// reference first), the native η then ν as little-endian f64 bits: two runs with the same
    /// digest moved the same, bit for bit.
    pub trace_digest: String,
    /// SHA-256 of every delivery (tick, link, arrival, the whole sample) and every loss of the
    /// channel (`shoal_channel::digest`); absent when the channel did not report it.
    #[serde(default)]
    pub channel_digest: Option<String>,
}

/// Lost wake-ups of a process-engine run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Wakeups {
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
