//! Actuator faults (paper eq. 7–8, docs/design.md §4.3, docs/faults.md): τ_act = Λ(t) τ + b(t) per channel.
//!
//! A fault is active for `start_tick ≤ k < end_tick`; its value is evaluated at t_k and held over
//! the tick. Per channel there are three quantities: the effectiveness λ (1 when healthy), the
//! bias b (0) and an optional stuck value that overrides both.
//!
//! **Combination.** Constant faults on one channel compose as independent faults do: the
//! effectivenesses of every active `effectiveness` fault multiply and the biases of every active
//! `bias` fault add (a fouled propeller on a weak motor; two loads pulling on one rudder).
//!
//! **Precedence.** A ramp or an intermittent fault *sets* its quantity while it acts. When such a
//! fault and others drive the same quantity of one channel at a tick, they are applied in start
//! order and the one that started last wins (a constant fault that started after it composes
//! with the value it set); faults starting on the same tick are ordered by schedule position (for
//! live faults: the order they were added). "Started last" rather than plain schedule order keeps
//! a ramp, which stays in effect forever once it has run, from silently masking a later fault
//! that happens to be listed before it. A stuck channel ignores every other fault on it.
//!
//! **Ramp** `{of, value}`: from the quantity's value at its start tick, as the faults that precede
//! it in that order give it (1 for λ, 0 for b if none), linearly in ticks to `value` at
//! `end_tick`, then held for the rest of the run.
//!
//! **Intermittent** `{of, value, duty, period_s}`: on for the first duty·period_s of every
//! period_s, measured from t(start_tick) and starting on. On, the quantity is `value`; off, it is
//! what the other faults give.

use shoal_protocol::time::tick_time;
use shoal_protocol::{Dof6, FaultAction, FaultQuantity, ScheduledFault};

/// Λ, b and the stuck overrides of one vehicle at one tick, native channel layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ActuatorState {
    /// λ per channel (diagonal of Λ), 1 when healthy.
    pub(crate) lambda: Dof6,
    /// b per channel, N or N·m.
    pub(crate) bias: Dof6,
    /// τ_act of a stuck channel, overriding λ and b.
    pub(crate) stuck: [Option<f64>; 6],
}

impl ActuatorState {
    /// Λ = I, b = 0, nothing stuck.
    pub(crate) const HEALTHY: Self = Self {
        lambda: [1.0; 6],
        bias: [0.0; 6],
        stuck: [None; 6],
    };

    /// τ_act = Λτ + b per channel, a stuck channel's value in place of it; slots ≥ `dof` are 0.
    pub(crate) fn apply(&self, tau: &Dof6, dof: usize) -> Dof6 {
        let mut out = [0.0; 6];
        for (i, o) in out.iter_mut().enumerate().take(dof) {
            *o = self.stuck[i].unwrap_or(self.lambda[i] * tau[i] + self.bias[i]);
        }
        out
    }
}

/// A fault the plant cannot apply.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(crate) enum FaultError {
    /// The fault's channel is past the vehicle's DOFs.
    #[error(
        "fault #{index} on vehicle {vehicle}: channel {channel} does not exist (the vehicle has {dof} DOFs)"
    )]
    Channel {
        index: usize,
        vehicle: u32,
        channel: usize,
        dof: usize,
    },
    /// A value the fault model cannot use: not finite, a ramp without an end or ending before it
    /// starts, a bad intermittent period or duty.
    #[error("fault #{index} on vehicle {vehicle}: {what}")]
    Invalid {
        index: usize,
        vehicle: u32,
        what: &'static str,
    },
}

/// Which per-channel quantity a fault drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Target {
    Lambda,
    Bias,
    Stuck,
}

impl Target {
    fn of(q: FaultQuantity) -> Self {
        match q {
            FaultQuantity::Effectiveness => Target::Lambda,
            FaultQuantity::Bias => Target::Bias,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Profile {
    /// Effectiveness, bias, stuck: `value` while active.
    Constant { value: f64 },
    /// `from` (filled in by `resolve_ramp_bases`) → `to` over [start_tick, end_tick], then held.
    Ramp { from: f64, to: f64, end_tick: u64 },
    /// `value` in the on-part of each period while active.
    Intermittent {
        value: f64,
        on_s: f64,
        period_s: f64,
    },
}

/// One actuator fault of one vehicle, reduced to what the per-tick evaluation needs.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ActuatorFault {
    start_tick: u64,
    /// Tie-break among equal start ticks: schedule position, then arrival order of live faults.
    seq: usize,
    end_tick: Option<u64>,
    channel: usize,
    target: Target,
    profile: Profile,
}

impl ActuatorFault {
    /// The value this fault gives its quantity at tick k, or None when it does not act at k.
    fn value_at(&self, k: u64, dt: f64) -> Option<f64> {
        if k < self.start_tick {
            return None;
        }
        match self.profile {
            Profile::Constant { value } => self.within_window(k).then_some(value),
            Profile::Ramp { from, to, end_tick } => {
                if k >= end_tick {
                    Some(to)
                } else {
                    let frac = (k - self.start_tick) as f64 / (end_tick - self.start_tick) as f64;
                    Some(from + (to - from) * frac)
                }
            }
            Profile::Intermittent {
                value,
                on_s,
                period_s,
            } => {
                if !self.within_window(k) {
                    return None;
                }
                // A tick that lands on a switching instant up to rounding counts as past it; the
                // tolerance is far below a tick and far above the rounding of k·dt.
                let tol = 1e-6 * dt;
                let elapsed = tick_time(k - self.start_tick, dt);
                let periods = ((elapsed + tol) / period_s).floor();
                let phase = elapsed - periods * period_s;
                (phase < on_s - tol).then_some(value)
            }
        }
    }

    fn within_window(&self, k: u64) -> bool {
        self.end_tick.is_none_or(|e| k < e)
    }
}

/// The actuator faults of one vehicle, in precedence order, with the ramps' start values resolved.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct VehicleFaults {
    vehicle: u32,
    dof: usize,
    dt: f64,
    faults: Vec<ActuatorFault>,
    next_seq: usize,
}

impl VehicleFaults {
    /// The actuator faults of `vehicle` (a `dof`-DOF vehicle) out of a run's schedule, which is
    /// taken in its own order; every other fault is ignored.
    pub(crate) fn new<'a>(
        vehicle: u32,
        dof: usize,
        dt: f64,
        schedule: impl IntoIterator<Item = &'a ScheduledFault>,
    ) -> Result<Self, FaultError> {
        let mut this = Self {
            vehicle,
            dof,
            dt,
            faults: Vec::new(),
            next_seq: 0,
        };
        for f in schedule {
            this.push(f)?;
        }
        this.resolve();
        Ok(this)
    }

    /// Whether `fault` is an actuator fault of this vehicle.
    fn concerns(&self, fault: &ScheduledFault) -> bool {
        fault.action.is_actuator() && fault.action.vehicle() == Some(self.vehicle)
    }

    /// Adds a (live) fault, ordered after every fault already held that starts on the same tick.
    /// Faults that are not actuator faults of this vehicle are ignored.
    pub(crate) fn add(&mut self, fault: &ScheduledFault) -> Result<(), FaultError> {
        self.push(fault)?;
        self.resolve();
        Ok(())
    }

    /// No actuator fault at all: the per-tick evaluation can be skipped.
    pub(crate) fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// Λ, b and the stuck overrides at tick k (pure: depends only on the faults held, k and dt).
    pub(crate) fn state_at(&self, k: u64) -> ActuatorState {
        Self::evaluate(&self.faults, k, self.dt)
    }

    fn evaluate(faults: &[ActuatorFault], k: u64, dt: f64) -> ActuatorState {
        let mut s = ActuatorState::HEALTHY;
        // Ascending precedence, so the last active fault of a quantity wins.
        for f in faults.iter().take_while(|f| f.start_tick <= k) {
            if let Some(v) = f.value_at(k, dt) {
                let constant = matches!(f.profile, Profile::Constant { .. });
                match f.target {
                    Target::Lambda if constant => s.lambda[f.channel] *= v,
                    Target::Bias if constant => s.bias[f.channel] += v,
                    Target::Lambda => s.lambda[f.channel] = v,
                    Target::Bias => s.bias[f.channel] = v,
                    Target::Stuck => s.stuck[f.channel] = Some(v),
                }
            }
        }
        s
    }

    fn push(&mut self, f: &ScheduledFault) -> Result<(), FaultError> {
        if !self.concerns(f) {
            return Ok(());
        }
        let invalid = |what| FaultError::Invalid {
            index: f.index,
            vehicle: self.vehicle,
            what,
        };
        let finite = |v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(invalid("value is not finite"))
            }
        };
        let (channel, target, profile) = match f.action {
            FaultAction::Effectiveness {
                actuator: channel,
                value,
                ..
            } => (
                channel,
                Target::Lambda,
                Profile::Constant {
                    value: finite(value)?,
                },
            ),
            FaultAction::Bias {
                actuator: channel,
                value,
                ..
            } => (
                channel,
                Target::Bias,
                Profile::Constant {
                    value: finite(value)?,
                },
            ),
            FaultAction::Stuck {
                actuator: channel,
                value,
                ..
            } => (
                channel,
                Target::Stuck,
                Profile::Constant {
                    value: finite(value)?,
                },
            ),
            FaultAction::Ramp {
                actuator: channel,
                of,
                value,
                ..
            } => {
                let end_tick = f
                    .end_tick
                    .ok_or_else(|| invalid("a ramp needs an end (until_s)"))?;
                if end_tick < f.start_tick {
                    return Err(invalid("the ramp ends before it starts"));
                }
                (
                    channel,
                    Target::of(of),
                    Profile::Ramp {
                        // Set by `resolve` before the fault is ever evaluated: the value
                        // the faults before it give at its start.
                        from: f64::NAN,
                        to: finite(value)?,
                        end_tick,
                    },
                )
            }
            FaultAction::Intermittent {
                actuator: channel,
                of,
                value,
                duty,
                period_s,
                ..
            } => {
                if !(period_s.is_finite() && period_s > 0.0) {
                    return Err(invalid("period_s must be positive and finite"));
                }
                if !(0.0..=1.0).contains(&duty) {
                    return Err(invalid("duty must be in [0, 1]"));
                }
                (
                    channel,
                    Target::of(of),
                    Profile::Intermittent {
                        value: finite(value)?,
                        on_s: duty * period_s,
                        period_s,
                    },
                )
            }
            _ => return Ok(()),
        };
        if channel >= self.dof {
            return Err(FaultError::Channel {
                index: f.index,
                vehicle: self.vehicle,
                channel,
                dof: self.dof,
            });
        }
        self.faults.push(ActuatorFault {
            start_tick: f.start_tick,
            seq: self.next_seq,
            end_tick: f.end_tick,
            channel,
            target,
            profile,
        });
        self.next_seq += 1;
        Ok(())
    }

    /// Sorts into precedence order and gives every ramp its start value. A ramp's start value only
    /// depends on the faults before it, so one pass in that order resolves them all (and a fault
    /// added later that starts earlier correctly changes a later ramp's start).
    fn resolve(&mut self) {
        self.faults.sort_by_key(|f| (f.start_tick, f.seq));
        for i in 0..self.faults.len() {
            let f = self.faults[i];
            if let Profile::Ramp { to, end_tick, .. } = f.profile {
                let before = Self::evaluate(&self.faults[..i], f.start_tick, self.dt);
                let from = match f.target {
                    Target::Lambda => before.lambda[f.channel],
                    // Ramps drive λ or b only (`Target::of`), never a stuck value.
                    Target::Bias | Target::Stuck => before.bias[f.channel],
                };
                self.faults[i].profile = Profile::Ramp { from, to, end_tick };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;
    const V: u32 = 2;

    fn fault(index: usize, start: u64, end: Option<u64>, action: FaultAction) -> ScheduledFault {
        ScheduledFault {
            index,
            at_s: tick_time(start, DT),
            until_s: end.map(|e| tick_time(e, DT)),
            start_tick: start,
            end_tick: end,
            action,
        }
    }

    fn eff(channel: usize, value: f64) -> FaultAction {
        FaultAction::Effectiveness {
            vehicle: V,
            actuator: channel,
            value,
        }
    }

    fn bias(channel: usize, value: f64) -> FaultAction {
        FaultAction::Bias {
            vehicle: V,
            actuator: channel,
            value,
        }
    }

    fn build(faults: &[ScheduledFault]) -> VehicleFaults {
        VehicleFaults::new(V, 6, DT, faults).unwrap()
    }

    #[test]
    fn healthy_without_faults_and_for_other_vehicles() {
        let other = FaultAction::Bias {
            vehicle: 9,
            actuator: 0,
            value: 3.0,
        };
        let link = FaultAction::LinkDown { from: 0, to: 2 };
        let crash = FaultAction::AgentCrash { vehicle: V };
        let vf = build(&[
            fault(0, 0, None, other),
            fault(1, 0, None, link),
            fault(2, 0, None, crash),
        ]);
        assert!(vf.is_empty());
        assert_eq!(vf.state_at(0), ActuatorState::HEALTHY);
        let tau = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        assert_eq!(ActuatorState::HEALTHY.apply(&tau, 6), tau);
        assert_eq!(
            ActuatorState::HEALTHY.apply(&tau, 3),
            [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]
        );
    }

    #[test]
    fn effectiveness_and_bias_windows() {
        let vf = build(&[
            fault(0, 100, Some(200), eff(0, 0.75)),
            fault(1, 150, None, bias(5, 5.0)),
        ]);
        assert_eq!(vf.state_at(99).lambda[0], 1.0);
        assert_eq!(vf.state_at(100).lambda[0], 0.75);
        assert_eq!(vf.state_at(199).lambda[0], 0.75);
        assert_eq!(vf.state_at(200).lambda[0], 1.0);
        assert_eq!(vf.state_at(149).bias[5], 0.0);
        assert_eq!(vf.state_at(150).bias[5], 5.0);
        assert_eq!(vf.state_at(1_000_000).bias[5], 5.0);
        let s = vf.state_at(170);
        let tau = [10.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        assert_eq!(s.apply(&tau, 6), [7.5, 1.0, 1.0, 1.0, 1.0, 6.0]);
    }

    #[test]
    fn stuck_overrides_lambda_and_bias() {
        let stuck = FaultAction::Stuck {
            vehicle: V,
            actuator: 1,
            value: -4.0,
        };
        let vf = build(&[
            fault(0, 0, None, eff(1, 0.5)),
            fault(1, 0, None, bias(1, 2.0)),
            fault(2, 10, Some(20), stuck),
        ]);
        let tau = [0.0, 10.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(vf.state_at(9).apply(&tau, 6)[1], 7.0);
        assert_eq!(vf.state_at(10).apply(&tau, 6)[1], -4.0);
        assert_eq!(vf.state_at(19).apply(&tau, 6)[1], -4.0);
        assert_eq!(vf.state_at(20).apply(&tau, 6)[1], 7.0);
    }

    #[test]
    fn ramp_from_healthy_then_held() {
        let ramp = FaultAction::Ramp {
            vehicle: V,
            actuator: 2,
            of: FaultQuantity::Effectiveness,
            value: 0.5,
        };
        let vf = build(&[fault(0, 100, Some(200), ramp)]);
        assert_eq!(vf.state_at(99).lambda[2], 1.0);
        assert_eq!(vf.state_at(100).lambda[2], 1.0);
        assert!((vf.state_at(150).lambda[2] - 0.75).abs() < 1e-15);
        assert!((vf.state_at(199).lambda[2] - 0.505).abs() < 1e-15);
        assert_eq!(vf.state_at(200).lambda[2], 0.5);
        assert_eq!(vf.state_at(10_000_000).lambda[2], 0.5);
    }

    #[test]
    fn ramp_starts_from_what_the_other_faults_give() {
        let ramp = FaultAction::Ramp {
            vehicle: V,
            actuator: 0,
            of: FaultQuantity::Bias,
            value: 10.0,
        };
        // The ramp is listed first but starts later: its start is the bias of 2 then active.
        let vf = build(&[
            fault(0, 50, Some(150), ramp),
            fault(1, 10, None, bias(0, 2.0)),
        ]);
        assert_eq!(vf.state_at(49).bias[0], 2.0);
        assert_eq!(vf.state_at(50).bias[0], 2.0);
        assert!((vf.state_at(100).bias[0] - 6.0).abs() < 1e-15);
        assert_eq!(vf.state_at(150).bias[0], 10.0);
        // A second ramp continues from the first one's held end value.
        let ramp2 = FaultAction::Ramp {
            vehicle: V,
            actuator: 0,
            of: FaultQuantity::Bias,
            value: 0.0,
        };
        let mut vf = vf;
        vf.add(&fault(2, 300, Some(400), ramp2)).unwrap();
        assert_eq!(vf.state_at(299).bias[0], 10.0);
        assert_eq!(vf.state_at(300).bias[0], 10.0);
        assert!((vf.state_at(350).bias[0] - 5.0).abs() < 1e-15);
        assert_eq!(vf.state_at(400).bias[0], 0.0);
    }

    #[test]
    fn overlapping_constant_faults_compose() {
        let vf = build(&[
            fault(0, 100, None, eff(0, 0.6)),
            fault(1, 20, Some(500), eff(0, 0.9)),
            fault(2, 100, Some(300), eff(0, 0.5)),
            fault(3, 50, Some(150), bias(1, 2.0)),
            fault(4, 100, None, bias(1, -0.5)),
        ]);
        assert_eq!(vf.state_at(50).lambda[0], 0.9);
        // Effectivenesses multiply, in start order (ties in schedule order).
        assert_eq!(vf.state_at(100).lambda[0], 0.9 * 0.6 * 0.5);
        assert_eq!(vf.state_at(300).lambda[0], 0.9 * 0.6);
        assert_eq!(vf.state_at(500).lambda[0], 0.6);
        // Biases add.
        assert_eq!(vf.state_at(60).bias[1], 2.0);
        assert_eq!(vf.state_at(120).bias[1], 2.0 - 0.5);
        assert_eq!(vf.state_at(150).bias[1], -0.5);
        // A live fault composes like a scripted one.
        let mut vf = vf;
        vf.add(&fault(7, 100, Some(200), eff(0, 0.5))).unwrap();
        assert_eq!(vf.state_at(150).lambda[0], 0.9 * 0.6 * 0.5 * 0.5);
        assert_eq!(vf.state_at(250).lambda[0], 0.9 * 0.6 * 0.5);
    }

    #[test]
    fn intermittent_on_off_pattern() {
        // 1 s period, 30 % duty at dt = 0.01: on for 30 ticks, off for 70, starting on.
        let inter = FaultAction::Intermittent {
            vehicle: V,
            actuator: 0,
            of: FaultQuantity::Effectiveness,
            value: 0.2,
            duty: 0.3,
            period_s: 1.0,
        };
        let vf = build(&[
            fault(0, 0, None, eff(0, 0.8)),
            fault(1, 1000, Some(1500), inter),
        ]);
        let lam = |k| vf.state_at(k).lambda[0];
        assert_eq!(lam(999), 0.8);
        for period in 0..5u64 {
            let k0 = 1000 + 100 * period;
            for k in k0..k0 + 30 {
                assert_eq!(lam(k), 0.2, "tick {k} should be on");
            }
            for k in k0 + 30..k0 + 100 {
                assert_eq!(lam(k), 0.8, "tick {k} should be off");
            }
        }
        assert_eq!(lam(1500), 0.8);
        // An intermittent bias with no end keeps switching, long after the start.
        let ib = FaultAction::Intermittent {
            vehicle: V,
            actuator: 3,
            of: FaultQuantity::Bias,
            value: 1.5,
            duty: 0.5,
            period_s: 0.1,
        };
        let vf = build(&[fault(0, 77_777, None, ib)]);
        let on: Vec<bool> = (77_777..77_777 + 20)
            .map(|k| vf.state_at(k).bias[3] == 1.5)
            .collect();
        let expect: Vec<bool> = (0..20).map(|i| i % 10 < 5).collect();
        assert_eq!(on, expect);
    }

    #[test]
    fn intermittent_switches_on_the_tick_at_its_instant_even_at_a_fine_step() {
        // dt = 1 ms, 0.1 s period, 30 % duty: on for ticks 0–29 of each period, off from 30.
        // The tolerance for rounding must stay far below a tick at any dt.
        let inter = FaultAction::Intermittent {
            vehicle: V,
            actuator: 1,
            of: FaultQuantity::Bias,
            value: 2.0,
            duty: 0.3,
            period_s: 0.1,
        };
        let dt = 0.001;
        let vf = VehicleFaults::new(V, 6, dt, &[fault(0, 0, None, inter)]).expect("valid");
        let on: Vec<u64> = (0..200)
            .filter(|&k| vf.state_at(k).bias[1] == 2.0)
            .collect();
        let expect: Vec<u64> = (0..200).filter(|k| k % 100 < 30).collect();
        assert_eq!(on, expect);
    }

    #[test]
    fn a_ramp_that_ends_where_it_starts_is_a_step_and_one_that_ends_before_is_refused() {
        let ramp = FaultAction::Ramp {
            vehicle: V,
            actuator: 0,
            of: FaultQuantity::Bias,
            value: 3.0,
        };
        let step = build(&[fault(0, 100, Some(100), ramp)]);
        assert_eq!(step.state_at(99).bias[0], 0.0);
        assert_eq!(step.state_at(100).bias[0], 3.0);
        assert!(VehicleFaults::new(V, 6, DT, &[fault(0, 100, Some(99), ramp)]).is_err());
    }

    #[test]
    fn intermittent_full_and_zero_duty() {
        let mk = |duty| FaultAction::Intermittent {
            vehicle: V,
            actuator: 0,
            of: FaultQuantity::Bias,
            value: 1.0,
            duty,
            period_s: 0.25,
        };
        let always = build(&[fault(0, 0, None, mk(1.0))]);
        let never = build(&[fault(0, 0, None, mk(0.0))]);
        for k in 0..1000 {
            assert_eq!(always.state_at(k).bias[0], 1.0);
            assert_eq!(never.state_at(k).bias[0], 0.0);
        }
    }

    #[test]
    fn invalid_faults_are_rejected() {
        let ramp_no_end = FaultAction::Ramp {
            vehicle: V,
            actuator: 0,
            of: FaultQuantity::Bias,
            value: 1.0,
        };
        assert!(VehicleFaults::new(V, 6, DT, &[fault(0, 0, None, ramp_no_end)]).is_err());
        assert!(matches!(
            VehicleFaults::new(V, 3, DT, &[fault(0, 0, None, eff(3, 0.5))]),
            Err(FaultError::Channel { channel: 3, .. })
        ));
        assert!(VehicleFaults::new(V, 6, DT, &[fault(0, 0, None, bias(0, f64::NAN))]).is_err());
        let bad_period = FaultAction::Intermittent {
            vehicle: V,
            actuator: 0,
            of: FaultQuantity::Bias,
            value: 1.0,
            duty: 0.5,
            period_s: 0.0,
        };
        assert!(VehicleFaults::new(V, 6, DT, &[fault(0, 0, None, bad_period)]).is_err());
    }
}
