//! The project's stated goals (BENCHMARKS.md, "Goals"), the limits of the benches' checks: a check
//! compares a measured figure with what the project promises, so it can fail on a slower
//! engine, and its line says whether the goal beyond the floor is met too.

use super::Check;

/// A figure to reach: `goal` is what the project aims for, `floor` what it accepts.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Goal {
    pub goal: f64,
    pub floor: f64,
}

/// The paper mission in the process engine, quiet machine, ticks/s.
pub(crate) const PAPER_PROCESSES: Goal = Goal {
    goal: 50_000.0,
    floor: 35_000.0,
};

/// The paper mission in the process engine beside busy loops: loaded ÷ quiet ticks/s of the
/// same bench run.
pub(crate) const PAPER_LOADED_RATIO: Goal = Goal {
    goal: 0.20,
    floor: 0.10,
};

/// The paper mission in the inline engine with the recorder on as `shoal run` sets it up (CSV,
/// MCAP and the digest, each on its own thread), ticks/s.
pub(crate) const PAPER_INLINE: Goal = Goal {
    goal: 200_000.0,
    floor: 150_000.0,
};

/// 100 generated followers (104 processes) in the process engine, ticks/s.
pub(crate) const FOLLOWERS_100_PROCESSES: Goal = Goal {
    goal: 2_000.0,
    floor: 2_000.0,
};

/// A tap, a stalled viewer or an agent driven from outside against none: ticks/s ratio.
pub(crate) const ATTACHED_RATIO: Goal = Goal {
    goal: 0.90,
    floor: 0.90,
};

/// The channel core on a full 100-agent graph at 10 Hz, samples/s: what the 100-follower
/// lockstep goal asks of it. 2 000 ticks/s at dt = 0.01 s is 20× real time, and real time is
/// 1 000 samples/s; below this the channel alone would hold the swarm under its goal.
pub(crate) const CHANNEL_100_SAMPLES: Goal = Goal {
    goal: FOLLOWERS_100_PROCESSES.goal * 0.01 * 1000.0,
    floor: FOLLOWERS_100_PROCESSES.floor * 0.01 * 1000.0,
};

impl Goal {
    /// The check of `value` against the floor; the name carries both figures and the detail
    /// says whether the goal is met.
    pub(crate) fn check(&self, what: &str, value: f64, detail: String) -> Check {
        let name = if self.goal == self.floor {
            format!("{what} (goal {})", figure(self.goal))
        } else {
            format!(
                "{what} (goal {}, floor {})",
                figure(self.goal),
                figure(self.floor)
            )
        };
        let verdict = if value >= self.goal {
            "goal met"
        } else if value >= self.floor {
            "floor met, goal not"
        } else {
            "below the floor"
        };
        Check::at_least(&name, value, self.floor, format!("{detail}; {verdict}"))
    }
}

/// 50000 → "50 000", 0.2 → "0.20".
fn figure(x: f64) -> String {
    if x >= 1000.0 {
        let n = x.round() as u64;
        let (hi, lo) = (n / 1000, n % 1000);
        format!("{hi} {lo:03}")
    } else {
        format!("{x:.2}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_figure_between_floor_and_goal_holds_and_says_the_goal_is_not_met() {
        let c = PAPER_PROCESSES.check("paper", 40_000.0, "x".into());
        assert!(c.holds);
        assert_eq!(c.limit, 35_000.0);
        assert_eq!(c.name, "paper (goal 50 000, floor 35 000)");
        assert!(c.detail.ends_with("floor met, goal not"), "{}", c.detail);
        let below = PAPER_PROCESSES.check("paper", 34_999.0, "x".into());
        assert!(!below.holds);
        assert!(below.detail.ends_with("below the floor"));
        let met = PAPER_LOADED_RATIO.check("loaded", 0.2, "x".into());
        assert!(
            met.holds && met.detail.ends_with("goal met"),
            "{}",
            met.detail
        );
        assert_eq!(met.name, "loaded (goal 0.20, floor 0.10)");
    }

    #[test]
    fn the_channel_goal_is_the_100_follower_lockstep_goal_in_samples() {
        // 2 000 ticks/s × 0.01 s per tick = 20× real time; 100 agents at 10 Hz = 1 000/s.
        assert_eq!(CHANNEL_100_SAMPLES.floor, 20_000.0);
        assert_eq!(
            ATTACHED_RATIO.check("x", 0.9, String::new()).name,
            "x (goal 0.90)"
        );
    }
}
