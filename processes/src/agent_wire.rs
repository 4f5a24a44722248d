//! An agent's spec in the join reply's fixed layout (docs/protocol.md §6): what a joining
//! agent process is built from. The control crate knows nothing of the wire; this module maps
//! its types to the reply's codes and back.

use shoal_agents::{
    AgentSpec, ConsensusForm, ControlGains, CrabMode, Feedforward, FollowerConfig, LeaderPath,
    ReferenceMode, TriggerRule,
};
use shoal_protocol::{Hold, VehicleKind};
use shoal_transport::join::{
    AGENT_DAFTC, AGENT_OPEN_LOOP, FollowerConfigWire, FormationSlot, JoinReply, LeaderPathWire,
    MAX_JOIN_OFFSETS, MAX_JOIN_POINTS, MAX_JOIN_STEPS, PATH_CIRCLE, PATH_LINE, PATH_NOT_CARRIED,
    PATH_SINE, PATH_WAYPOINTS, TauStep,
};

/// An agent spec written into and read back from a join reply.
pub trait JoinCodec: Sized {
    /// Write this vehicle agent's configuration into `reply` (docs/protocol.md §6): its kind,
    /// the DAFTC configuration or the open-loop schedule, and the graph's formation offsets.
    fn write_join(&self, reply: &mut JoinReply) -> Result<(), JoinSpecError>;
    /// The agent a join reply describes: the inverse of [`JoinCodec::write_join`].
    fn from_join(reply: &JoinReply) -> Result<Self, JoinSpecError>;
}

/// A leader path as the join reply carries it.
pub trait PathWire: Sized {
    /// The path as the join reply carries it (a waypoint path longer than the reply holds is
    /// `PATH_NOT_CARRIED`, with its length).
    fn to_wire(&self) -> LeaderPathWire;
    /// The path a join reply carries, if it carries one.
    fn from_wire(w: &LeaderPathWire) -> Option<Self>;
}

/// Why an agent spec does not fit the join reply, or a join reply is not an agent spec.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JoinSpecError {
    /// The leader's agent is not handed out by a join: it is not a vehicle.
    #[error("node 0 is the leader, not a vehicle: it cannot be joined")]
    Leader,
    /// More entries than the fixed-layout reply holds.
    #[error("{what}: {len} entries, the join reply holds at most {max}")]
    TooMany {
        /// Which table.
        what: &'static str,
        /// Entries it has.
        len: usize,
        /// Entries the reply holds.
        max: usize,
    },
    /// A code the protocol does not define.
    #[error("join reply: {field} = {code} is not a known code")]
    UnknownCode {
        /// The field.
        field: &'static str,
        /// Its value.
        code: u64,
    },
}

fn code<T: Copy>(field: &'static str, value: u32, table: &[T]) -> Result<T, JoinSpecError> {
    table
        .get(value as usize)
        .copied()
        .ok_or(JoinSpecError::UnknownCode {
            field,
            code: value as u64,
        })
}

/// Index of `value` in `table` (the wire code), as the join reply spells it.
fn index_of<T: PartialEq>(value: T, table: &[T]) -> u32 {
    table.iter().position(|t| *t == value).unwrap_or(0) as u32
}

const REFERENCES: [ReferenceMode; 2] = [ReferenceMode::Leader, ReferenceMode::Consensus];
const CONSENSUS: [ConsensusForm; 2] = [ConsensusForm::DelayRobust, ConsensusForm::Reconstructed];
const CRABS: [CrabMode; 2] = [CrabMode::Ilos, CrabMode::None];
const FEEDFORWARDS: [Feedforward; 2] = [Feedforward::None, Feedforward::Nominal];

impl JoinCodec for AgentSpec {
    fn write_join(&self, reply: &mut JoinReply) -> Result<(), JoinSpecError> {
        match self {
            AgentSpec::Leader { .. } => Err(JoinSpecError::Leader),
            AgentSpec::OpenLoop { id, schedule } => {
                if schedule.len() > MAX_JOIN_STEPS {
                    return Err(JoinSpecError::TooMany {
                        what: "tau_schedule",
                        len: schedule.len(),
                        max: MAX_JOIN_STEPS,
                    });
                }
                reply.vehicle_id = *id;
                reply.agent_kind = AGENT_OPEN_LOOP;
                reply.follower = FollowerConfigWire::ZERO;
                reply.offsets_len = 0;
                reply.schedule_len = schedule.len() as u32;
                for (slot, (tick, tau)) in reply.schedule.iter_mut().zip(schedule) {
                    *slot = TauStep {
                        tick: *tick,
                        tau: *tau,
                    };
                }
                Ok(())
            }
            AgentSpec::Follower(cfg) => {
                if cfg.offsets.len() > MAX_JOIN_OFFSETS {
                    return Err(JoinSpecError::TooMany {
                        what: "formation offsets",
                        len: cfg.offsets.len(),
                        max: MAX_JOIN_OFFSETS,
                    });
                }
                reply.vehicle_id = cfg.id;
                reply.agent_kind = AGENT_DAFTC;
                reply.dt = cfg.dt;
                reply.follower = follower_wire(cfg);
                reply.schedule_len = 0;
                reply.offsets_len = cfg.offsets.len() as u32;
                for (slot, (id, h)) in reply.offsets.iter_mut().zip(&cfg.offsets) {
                    *slot = FormationSlot {
                        id: *id,
                        _pad: 0,
                        offset_ned_m: *h,
                    };
                }
                Ok(())
            }
        }
    }

    fn from_join(reply: &JoinReply) -> Result<AgentSpec, JoinSpecError> {
        let len = |what, n: u32, max| {
            let n = n as usize;
            if n > max {
                Err(JoinSpecError::TooMany { what, len: n, max })
            } else {
                Ok(n)
            }
        };
        match reply.agent_kind {
            AGENT_OPEN_LOOP => {
                let n = len("tau_schedule", reply.schedule_len, MAX_JOIN_STEPS)?;
                Ok(AgentSpec::OpenLoop {
                    id: reply.vehicle_id,
                    schedule: reply.schedule[..n]
                        .iter()
                        .map(|s| (s.tick, s.tau))
                        .collect(),
                })
            }
            AGENT_DAFTC => {
                let n = len("formation offsets", reply.offsets_len, MAX_JOIN_OFFSETS)?;
                let kind = VehicleKind::from_dof(reply.dof as usize).ok_or(
                    JoinSpecError::UnknownCode {
                        field: "dof",
                        code: reply.dof as u64,
                    },
                )?;
                let offsets = reply.offsets[..n]
                    .iter()
                    .map(|s| (s.id, s.offset_ned_m))
                    .collect();
                let cfg = follower_config(&reply.follower, reply.vehicle_id, reply.dt, kind)?;
                Ok(AgentSpec::Follower(Box::new(FollowerConfig {
                    offsets,
                    ..cfg
                })))
            }
            other => Err(JoinSpecError::UnknownCode {
                field: "agent_kind",
                code: other as u64,
            }),
        }
    }
}

impl PathWire for LeaderPath {
    fn to_wire(&self) -> LeaderPathWire {
        let mut w = LeaderPathWire::ZERO;
        match self {
            LeaderPath::Sine {
                speed_mps,
                amplitude_m,
                omega_radps,
                start_ned_m,
            } => {
                w.kind = PATH_SINE;
                (w.speed_mps, w.amplitude_m, w.omega_radps) =
                    (*speed_mps, *amplitude_m, *omega_radps);
                w.start_ned_m = *start_ned_m;
            }
            LeaderPath::Line {
                speed_mps,
                heading_rad,
                start_ned_m,
            } => {
                w.kind = PATH_LINE;
                (w.speed_mps, w.heading_rad, w.start_ned_m) =
                    (*speed_mps, *heading_rad, *start_ned_m);
            }
            LeaderPath::Circle {
                center_ned_m,
                radius_m,
                speed_mps,
                phase_rad,
            } => {
                w.kind = PATH_CIRCLE;
                (w.center_ned_m, w.radius_m) = (*center_ned_m, *radius_m);
                (w.speed_mps, w.phase_rad) = (*speed_mps, *phase_rad);
            }
            LeaderPath::Waypoints {
                points_ned_m,
                speed_mps,
                turn_radius_m,
            } => {
                w.points_len = points_ned_m.len().min(u32::MAX as usize) as u32;
                (w.speed_mps, w.turn_radius_m) = (*speed_mps, *turn_radius_m);
                if points_ned_m.len() > MAX_JOIN_POINTS {
                    w.kind = PATH_NOT_CARRIED;
                } else {
                    w.kind = PATH_WAYPOINTS;
                    w.points_ned_m[..points_ned_m.len()].copy_from_slice(points_ned_m);
                }
            }
        }
        w
    }

    fn from_wire(w: &LeaderPathWire) -> Option<Self> {
        Some(match w.kind {
            PATH_SINE => LeaderPath::Sine {
                speed_mps: w.speed_mps,
                amplitude_m: w.amplitude_m,
                omega_radps: w.omega_radps,
                start_ned_m: w.start_ned_m,
            },
            PATH_LINE => LeaderPath::Line {
                speed_mps: w.speed_mps,
                heading_rad: w.heading_rad,
                start_ned_m: w.start_ned_m,
            },
            PATH_CIRCLE => LeaderPath::Circle {
                center_ned_m: w.center_ned_m,
                radius_m: w.radius_m,
                speed_mps: w.speed_mps,
                phase_rad: w.phase_rad,
            },
            PATH_WAYPOINTS if w.points_len as usize <= MAX_JOIN_POINTS => LeaderPath::Waypoints {
                points_ned_m: w.points_ned_m[..w.points_len as usize].to_vec(),
                speed_mps: w.speed_mps,
                turn_radius_m: w.turn_radius_m,
            },
            _ => return None,
        })
    }
}

fn follower_wire(cfg: &FollowerConfig) -> FollowerConfigWire {
    let g = &cfg.gains;
    let mut w = FollowerConfigWire {
        offset_ned_m: cfg.offset_ned_m,
        reference: index_of(cfg.reference, &REFERENCES),
        consensus: index_of(cfg.consensus, &CONSENSUS),
        crab: index_of(cfg.crab, &CRABS),
        feedforward: index_of(cfg.feedforward, &FEEDFORWARDS),
        hold: cfg.hold as u32,
        neighbor_timeout_s: cfg.neighbor_timeout_s,
        consensus_bound_m: cfg.consensus_bound_m,
        heartbeat_s: cfg.heartbeat_s,
        nominal_model_error: cfg.nominal_model_error,
        k: g.k,
        k_s: g.k_s,
        k_r: g.k_r,
        epsilon: g.epsilon,
        gamma_w: g.gamma_w,
        sigma_w: g.sigma_w,
        gamma_lambda: g.gamma_lambda,
        sigma_lambda: g.sigma_lambda,
        lambda_min: g.lambda_min,
        lambda_deadzone: g.lambda_deadzone,
        rbf_neurons: g.rbf_neurons as u64,
        rbf_width: g.rbf_width,
        trigger_weights: cfg.trigger_weights,
        ..FollowerConfigWire::ZERO
    };
    match cfg.trigger {
        TriggerRule::Dynamic {
            alpha,
            beta,
            gamma,
            sigma0,
            sigma_min,
        } => {
            w.trigger_rule = 0;
            (w.trigger_alpha, w.trigger_beta, w.trigger_gamma) = (alpha, beta, gamma);
            (w.trigger_sigma0, w.trigger_sigma_min) = (sigma0, sigma_min);
        }
        TriggerRule::Static { threshold } => {
            w.trigger_rule = 1;
            w.trigger_threshold = threshold;
        }
        TriggerRule::Periodic { period_ticks } => {
            w.trigger_rule = 2;
            w.trigger_period_ticks = period_ticks;
        }
    }
    if let Some(limits) = &cfg.tau_max {
        // Entries past the sixth would be ignored by the controller anyway.
        w.has_tau_max = 1;
        w.tau_max_len = limits.len().min(6) as u32;
        for (slot, v) in w.tau_max.iter_mut().zip(limits) {
            *slot = *v;
        }
    }
    w
}

fn follower_config(
    w: &FollowerConfigWire,
    id: u32,
    dt: f64,
    kind: VehicleKind,
) -> Result<FollowerConfig, JoinSpecError> {
    let trigger = match w.trigger_rule {
        0 => TriggerRule::Dynamic {
            alpha: w.trigger_alpha,
            beta: w.trigger_beta,
            gamma: w.trigger_gamma,
            sigma0: w.trigger_sigma0,
            sigma_min: w.trigger_sigma_min,
        },
        1 => TriggerRule::Static {
            threshold: w.trigger_threshold,
        },
        2 => TriggerRule::Periodic {
            period_ticks: w.trigger_period_ticks,
        },
        other => {
            return Err(JoinSpecError::UnknownCode {
                field: "trigger_rule",
                code: other as u64,
            });
        }
    };
    let tau_max =
        (w.has_tau_max == 1).then(|| w.tau_max[..(w.tau_max_len as usize).min(6)].to_vec());
    Ok(FollowerConfig {
        id,
        dt,
        kind,
        offset_ned_m: w.offset_ned_m,
        offsets: Vec::new(),
        reference: code("reference", w.reference, &REFERENCES)?,
        consensus: code("consensus", w.consensus, &CONSENSUS)?,
        crab: code("crab", w.crab, &CRABS)?,
        neighbor_timeout_s: w.neighbor_timeout_s,
        consensus_bound_m: w.consensus_bound_m,
        heartbeat_s: w.heartbeat_s,
        feedforward: code("feedforward", w.feedforward, &FEEDFORWARDS)?,
        gains: ControlGains {
            k: w.k,
            k_s: w.k_s,
            k_r: w.k_r,
            epsilon: w.epsilon,
            gamma_w: w.gamma_w,
            sigma_w: w.sigma_w,
            gamma_lambda: w.gamma_lambda,
            sigma_lambda: w.sigma_lambda,
            lambda_min: w.lambda_min,
            lambda_deadzone: w.lambda_deadzone,
            rbf_neurons: w.rbf_neurons as usize,
            rbf_width: w.rbf_width,
        },
        nominal_model_error: w.nominal_model_error,
        tau_max,
        trigger,
        hold: Hold::from_code(w.hold).ok_or(JoinSpecError::UnknownCode {
            field: "hold",
            code: w.hold as u64,
        })?,
        trigger_weights: w.trigger_weights,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn follower(kind: VehicleKind, trigger: TriggerRule, tau_max: Option<Vec<f64>>) -> AgentSpec {
        AgentSpec::Follower(follower_config(kind, trigger, tau_max))
    }

    fn follower_config(
        kind: VehicleKind,
        trigger: TriggerRule,
        tau_max: Option<Vec<f64>>,
    ) -> Box<FollowerConfig> {
        Box::new(FollowerConfig {
            id: 3,
            dt: 0.01,
            kind,
            offset_ned_m: [-10.0, 4.0, 5.0],
            offsets: vec![(0, [0.0; 3]), (2, [-5.0, 5.0, 0.0]), (3, [-10.0, 4.0, 5.0])],
            reference: ReferenceMode::Consensus,
            consensus: ConsensusForm::Reconstructed,
            crab: CrabMode::None,
            neighbor_timeout_s: 5.5,
            consensus_bound_m: 4.5,
            heartbeat_s: 2.25,
            feedforward: Feedforward::Nominal,
            gains: ControlGains {
                rbf_neurons: 17,
                ..ControlGains::PAPER
            },
            nominal_model_error: 0.1,
            tau_max,
            trigger,
            hold: Hold::Predictive,
            trigger_weights: std::array::from_fn(|i| 1.0 + i as f64),
        })
    }

    fn leader() -> AgentSpec {
        AgentSpec::Leader {
            path: LeaderPath::Line {
                speed_mps: 1.0,
                heading_rad: 0.0,
                start_ned_m: [0.0; 3],
            },
            dt: 0.01,
            period_ticks: 1,
        }
    }

    fn round_trip(spec: &AgentSpec, dof: u32) -> AgentSpec {
        let mut reply = Box::new(JoinReply::EMPTY);
        reply.dof = dof;
        spec.write_join(&mut reply).expect("fits");
        AgentSpec::from_join(&reply).expect("decodes")
    }

    #[test]
    fn every_follower_setting_crosses_the_join_reply_unchanged() {
        let rules = [
            TriggerRule::Dynamic {
                alpha: 0.5,
                beta: 1.5,
                gamma: 5.0,
                sigma0: 10.0,
                sigma_min: 0.001,
            },
            TriggerRule::Static { threshold: 0.25 },
            TriggerRule::Periodic { period_ticks: 7 },
        ];
        for rule in rules {
            for tau_max in [None, Some(vec![]), Some(vec![41.0, 5.0, 4.47])] {
                let spec = follower(VehicleKind::Auv, rule, tau_max.clone());
                assert_eq!(round_trip(&spec, 6), spec, "{rule:?} {tau_max:?}");
                let spec = follower(VehicleKind::Usv, rule, tau_max);
                assert_eq!(round_trip(&spec, 3), spec);
            }
        }
    }

    #[test]
    fn the_first_entry_of_every_code_table_crosses_too() {
        // The other round trip uses the second entry of each table (consensus, reconstructed,
        // no crab, nominal feed-forward); a code written as 1 for everything would pass it.
        let mut cfg = follower_config(
            VehicleKind::Usv,
            TriggerRule::Static { threshold: 1.0 },
            None,
        );
        cfg.reference = ReferenceMode::Leader;
        cfg.consensus = ConsensusForm::DelayRobust;
        cfg.crab = CrabMode::Ilos;
        cfg.feedforward = Feedforward::None;
        let spec = AgentSpec::Follower(cfg);
        assert_eq!(round_trip(&spec, 3), spec);
    }

    #[test]
    fn every_agent_names_its_node() {
        assert_eq!(
            follower(
                VehicleKind::Auv,
                TriggerRule::Static { threshold: 1.0 },
                None
            )
            .id(),
            3
        );
        let open = AgentSpec::OpenLoop {
            id: 7,
            schedule: vec![],
        };
        assert_eq!(open.id(), 7);
        assert_eq!(leader().id(), 0);
    }

    #[test]
    fn a_reply_holds_exactly_its_capacity_and_refuses_one_more() {
        let mut reply = Box::new(JoinReply::EMPTY);
        reply.dof = 3;
        let full = AgentSpec::OpenLoop {
            id: 4,
            schedule: vec![(5, [1.0; 6]); MAX_JOIN_STEPS],
        };
        full.write_join(&mut reply).expect("a full schedule fits");
        assert_eq!(AgentSpec::from_join(&reply).expect("decodes"), full);
        reply.schedule_len = MAX_JOIN_STEPS as u32 + 1;
        assert!(matches!(
            AgentSpec::from_join(&reply),
            Err(JoinSpecError::TooMany {
                what: "tau_schedule",
                ..
            })
        ));

        let mut cfg = follower_config(
            VehicleKind::Usv,
            TriggerRule::Static { threshold: 1.0 },
            None,
        );
        cfg.offsets = (0..MAX_JOIN_OFFSETS as u32)
            .map(|i| (i, [i as f64, 0.0, 0.0]))
            .collect();
        let spec = AgentSpec::Follower(cfg.clone());
        assert_eq!(round_trip(&spec, 3), spec, "512 offsets fit");
        reply.agent_kind = AGENT_DAFTC;
        spec.write_join(&mut reply).expect("fits");
        reply.offsets_len = MAX_JOIN_OFFSETS as u32 + 1;
        assert!(matches!(
            AgentSpec::from_join(&reply),
            Err(JoinSpecError::TooMany {
                what: "formation offsets",
                ..
            })
        ));
        cfg.offsets.push((9999, [0.0; 3]));
        assert!(matches!(
            AgentSpec::Follower(cfg).write_join(&mut reply),
            Err(JoinSpecError::TooMany {
                max: MAX_JOIN_OFFSETS,
                ..
            })
        ));

        let most = LeaderPath::Waypoints {
            points_ned_m: (0..MAX_JOIN_POINTS).map(|i| [i as f64, 1.0]).collect(),
            speed_mps: 1.0,
            turn_radius_m: 0.5,
        };
        let w = most.to_wire();
        assert_eq!(w.kind, PATH_WAYPOINTS, "64 points are carried");
        assert_eq!(LeaderPath::from_wire(&w), Some(most));
        let mut lying = w;
        lying.points_len = MAX_JOIN_POINTS as u32 + 1;
        assert_eq!(
            LeaderPath::from_wire(&lying),
            None,
            "a length beyond the array is refused"
        );
    }

    #[test]
    fn every_leader_path_crosses_the_join_reply_unless_it_has_too_many_points() {
        let paths = [
            LeaderPath::Sine {
                speed_mps: 1.5,
                amplitude_m: 10.0,
                omega_radps: 0.05,
                start_ned_m: [1.0, 2.0, 0.5],
            },
            LeaderPath::Line {
                speed_mps: 1.0,
                heading_rad: 0.3,
                start_ned_m: [0.0, -4.0, 0.0],
            },
            LeaderPath::Circle {
                center_ned_m: [5.0, 6.0],
                radius_m: 40.0,
                speed_mps: 2.0,
                phase_rad: -1.0,
            },
            LeaderPath::Waypoints {
                points_ned_m: vec![[0.0, 0.0], [100.0, 0.0], [100.0, 50.0]],
                speed_mps: 1.2,
                turn_radius_m: 8.0,
            },
        ];
        for path in paths {
            assert_eq!(LeaderPath::from_wire(&path.to_wire()), Some(path.clone()));
        }
        let long = LeaderPath::Waypoints {
            points_ned_m: vec![[1.0, 1.0]; MAX_JOIN_POINTS + 1],
            speed_mps: 1.0,
            turn_radius_m: 5.0,
        };
        let w = long.to_wire();
        assert_eq!(
            (w.kind, w.points_len),
            (PATH_NOT_CARRIED, MAX_JOIN_POINTS as u32 + 1)
        );
        assert_eq!(LeaderPath::from_wire(&w), None);
    }

    #[test]
    fn an_open_loop_schedule_crosses_in_order_and_the_leader_is_refused() {
        let spec = AgentSpec::OpenLoop {
            id: 4,
            schedule: vec![(100, [1.0, 0.0, 2.0, 0.0, 0.0, 0.0]), (0, [0.5; 6])],
        };
        assert_eq!(round_trip(&spec, 3), spec);
        let leader = leader();
        let mut reply = Box::new(JoinReply::EMPTY);
        assert_eq!(leader.write_join(&mut reply), Err(JoinSpecError::Leader));
        let too_long = AgentSpec::OpenLoop {
            id: 4,
            schedule: vec![(0, [0.0; 6]); MAX_JOIN_STEPS + 1],
        };
        assert!(matches!(
            too_long.write_join(&mut reply),
            Err(JoinSpecError::TooMany {
                max: MAX_JOIN_STEPS,
                ..
            })
        ));
        reply.agent_kind = 9;
        assert!(matches!(
            AgentSpec::from_join(&reply),
            Err(JoinSpecError::UnknownCode {
                field: "agent_kind",
                ..
            })
        ));
    }
}
