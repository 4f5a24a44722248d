//! What Foxglove is shown, as the SDK's typed messages: one place that turns a recorded tick into
//! poses, transforms, a 3D scene and the plot values, shared by the MCAP recording and the live
//! WebSocket server so that a layout opens either the same way.
//!
//! Topics (protobuf messages, the schemas the SDK ships or derives):
//! - `/vehicle/<id>/pose`: `foxglove.PoseInFrame` in frame `ned`, every vehicle, the leader (0)
//!   included; orientation is the zyx (ψ, θ, φ) quaternion.
//! - `/vehicle/<id>/state`: [`ShoalVehicleState`] (every vehicle but the leader): the true
//!   formation error, speed, τ, τ_act and the controller's telemetry (σ, λ̂, b̂, …) for the Plot
//!   panel.
//! - `/tf`: `foxglove.FrameTransforms`: `world` → `ned` (a half turn about north, so Foxglove's
//!   z-up display shows depth downward) and `ned` → `vehicle_<id>` for every vehicle.
//! - `/scene`: `foxglove.SceneUpdate`: each vehicle's shape in its own frame (a hull for a USV, a
//!   torpedo for an AUV, an arrow for the leader's reference) with its name, every follower's
//!   formation slot p₀ + h_i, the links that are up and a marker on each vehicle that triggered
//!   since the last frame.
//!
//! Time base: every message's log time (and every `timestamp` inside) is the simulated time
//! t_k = k·dt in nanoseconds counted from the start of the run (Foxglove shows it as a time on
//! 1 January 1970); the same clock in a recording and on a live connection.

use std::collections::BTreeSet;

use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive, Duration, FrameTransform,
    FrameTransforms, LinePrimitive, Point3, Pose, PoseInFrame, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3, line_primitive,
};
use shoal_engine::{Member, Role, Roster};
use shoal_protocol::{
    Event, EventKind, TELEMETRY_DAFTC, TELEMETRY_NONE, TELEMETRY_WAITING, VehicleKind,
    VehicleRecord,
};

/// The pose topic of vehicle `id`.
pub(crate) fn pose_topic(id: u32) -> String {
    format!("/vehicle/{id}/pose")
}

/// The state (plot) topic of vehicle `id` (not the leader's).
pub(crate) fn state_topic(id: u32) -> String {
    format!("/vehicle/{id}/state")
}

/// The transforms.
pub(crate) const TF_TOPIC: &str = "/tf";
/// The 3D scene.
pub(crate) const SCENE_TOPIC: &str = "/scene";

/// One vehicle at a recorded tick, for the Plot panel (a schema derived by the SDK). Vectors are
/// in the vehicle's native layout (3 for a USV: X, Y, N; 6 for an AUV); the actuator names are in
/// the channel metadata. Absent values (no slot, no controller) are left out.
#[derive(Debug, Clone, PartialEq, foxglove::Encode)]
pub(crate) struct ShoalVehicleState {
    /// t_k, s.
    pub(crate) t: f64,
    /// The vehicle's id.
    pub(crate) id: u32,
    /// Full-layout body velocity [u, v, w, p, q, r].
    pub(crate) nu: Vec<f64>,
    /// ‖(u, v, w)‖, m/s.
    pub(crate) speed_mps: f64,
    /// The true formation error ‖p_i − p₀ − h_i‖, m (absent without a slot).
    pub(crate) err_m: Option<f64>,
    /// The commanded generalised force τ.
    pub(crate) tau: Vec<f64>,
    /// The force the actuators applied, τ_act.
    pub(crate) tau_act: Vec<f64>,
    /// `none`, `waiting`, `daftc` or `unknown`.
    pub(crate) controller: String,
    /// Whether the vehicle's trigger fired at this tick.
    pub(crate) triggered: bool,
    /// The trigger's threshold σ.
    pub(crate) sigma: Option<f64>,
    /// The trigger's ξ².
    pub(crate) xi_sq: Option<f64>,
    /// ‖s‖, the sliding variable's norm.
    pub(crate) s_norm: Option<f64>,
    /// ‖Ŵ‖, the RBF weights' norm.
    pub(crate) w_hat_norm: Option<f64>,
    /// λ̂, the estimated actuator effectiveness (native layout; empty without a controller).
    pub(crate) lambda_hat: Vec<f64>,
    /// b̂, the estimated actuator bias (native layout; empty without a controller).
    pub(crate) bhat: Vec<f64>,
}

/// One row of `events.csv` (a schema derived by the SDK); absent fields are left out.
#[derive(Debug, Clone, PartialEq, foxglove::Encode)]
pub(crate) struct ShoalEvent {
    /// t_k of the event's tick, s.
    pub(crate) t: f64,
    /// The `kind` column of events.csv.
    pub(crate) kind: String,
    /// The node it concerns.
    pub(crate) node: Option<i64>,
    /// Sending end of the link.
    pub(crate) from: Option<i64>,
    /// Receiving end of the link.
    pub(crate) to: Option<i64>,
    /// The sample's per-sender sequence number.
    pub(crate) seq: Option<i64>,
    /// t_sent of the sample, s.
    pub(crate) sent_t: Option<f64>,
    /// Arrival time of a delivered copy, s.
    pub(crate) arrival_t: Option<f64>,
    /// The kind's number.
    pub(crate) value: Option<f64>,
    /// The detail column.
    pub(crate) detail: String,
}

impl ShoalEvent {
    /// The message of one event of tick t.
    pub(crate) fn of(e: &Event, t: f64) -> Self {
        let int = |v: i64| (v >= 0).then_some(v);
        let num = |v: f64| v.is_finite().then_some(v);
        Self {
            t,
            kind: e.kind().map_or("unknown", |k| k.as_str()).to_string(),
            node: int(i64::from(e.node)),
            from: int(i64::from(e.from)),
            to: int(i64::from(e.to)),
            seq: int(e.seq),
            sent_t: num(e.sent_t),
            arrival_t: num(e.arrival_t),
            value: num(e.value),
            detail: e.detail_str().to_string(),
        }
    }
}

/// Simulated time t (s) as the log time, ns from the start of the run.
pub(crate) fn log_time_ns(t: f64) -> u64 {
    let ns = t * 1e9;
    if ns.is_finite() && ns > 0.0 {
        ns.round() as u64
    } else {
        0
    }
}

pub(crate) fn stamp(ns: u64) -> Timestamp {
    Timestamp::new(
        u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
        (ns % 1_000_000_000) as u32,
    )
}

/// The body-to-NED rotation of zyx Euler angles (roll φ, pitch θ, yaw ψ) as [x, y, z, w].
pub(crate) fn quaternion_zyx(phi: f64, theta: f64, psi: f64) -> [f64; 4] {
    let (sr, cr) = (phi / 2.0).sin_cos();
    let (sp, cp) = (theta / 2.0).sin_cos();
    let (sy, cy) = (psi / 2.0).sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

fn quat([x, y, z, w]: [f64; 4]) -> Quaternion {
    Quaternion { x, y, z, w }
}

fn vec3(x: f64, y: f64, z: f64) -> Vector3 {
    Vector3 { x, y, z }
}

fn pose_of(position: [f64; 3], q: [f64; 4]) -> Pose {
    Pose {
        position: Some(vec3(position[0], position[1], position[2])),
        orientation: Some(quat(q)),
    }
}

const IDENTITY: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

/// world → ned: a half turn about north, i.e. (x, y, z) ↦ (x, −y, −z).
const WORLD_TO_NED: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

/// The pose of a full-layout η in frame `ned`.
pub(crate) fn pose_in_frame(ns: u64, eta: &[f64; 6]) -> PoseInFrame {
    PoseInFrame {
        timestamp: Some(stamp(ns)),
        frame_id: "ned".into(),
        pose: Some(pose_of(
            [eta[0], eta[1], eta[2]],
            quaternion_zyx(eta[3], eta[4], eta[5]),
        )),
    }
}

/// What the scene knows about one vehicle.
#[derive(Debug, Clone)]
pub(crate) struct SceneVehicle {
    /// Its id.
    pub(crate) id: u32,
    /// USV or AUV.
    pub(crate) kind: VehicleKind,
    /// Its name.
    pub(crate) name: String,
    /// Its formation offset h_i (NED, from the leader), if it has a slot.
    pub(crate) offset: Option<[f64; 3]>,
    /// Its frame in `/tf`.
    pub(crate) frame: String,
}

/// Every message of one frame (a recorded or a shown tick).
pub(crate) struct FrameMessages {
    /// The log time, ns.
    pub(crate) ns: u64,
    /// The leader's pose.
    pub(crate) leader_pose: PoseInFrame,
    /// Every vehicle's pose and state (roster vehicle order).
    pub(crate) vehicles: Vec<(PoseInFrame, ShoalVehicleState)>,
    /// `/tf`.
    pub(crate) transforms: FrameTransforms,
    /// `/scene`'s entities that change between frames (the slots, the links, the trigger
    /// markers); the whole update is [`SceneState::scene_update`].
    pub(crate) scene_changing: Vec<SceneEntity>,
}

/// The scene's memory between frames: which links are up (a link is up from a delivery over it
/// until a copy is lost to `link_down` on it) and who triggered since the last frame.
pub(crate) struct SceneState {
    vehicles: Vec<SceneVehicle>,
    /// The leader's and every vehicle's shape and name, in their own frames: the same at every
    /// frame but for the timestamp, which is left out here.
    fixed: Vec<SceneEntity>,
    links: BTreeSet<(u32, u32)>,
    triggered: BTreeSet<u32>,
}

/// How long a trigger marker stays, ns of simulated time.
const TRIGGER_MARKER_NS: u64 = 400_000_000;

impl SceneState {
    /// The scene of `roster`.
    pub(crate) fn new(roster: &Roster) -> Self {
        let leader_name = roster
            .members
            .iter()
            .find(|n| n.role == Role::Leader)
            .map_or_else(|| "leader".to_string(), |n| n.name.clone());
        let vehicles: Vec<SceneVehicle> = roster.vehicles().map(scene_vehicle).collect();
        Self {
            fixed: fixed_entities(&leader_name, &vehicles),
            vehicles,
            links: BTreeSet::new(),
            triggered: BTreeSet::new(),
        }
    }

    /// The vehicles (roster order).
    pub(crate) fn vehicles(&self) -> &[SceneVehicle] {
        &self.vehicles
    }

    /// One event of the tick being recorded.
    pub(crate) fn event(&mut self, e: &Event) {
        let link = (u32::try_from(e.from).ok(), u32::try_from(e.to).ok());
        match e.kind() {
            Some(EventKind::Delivery) => {
                if let (Some(f), Some(t)) = link {
                    self.links.insert((f, t));
                }
            }
            Some(EventKind::Loss) if e.detail_str() == "link_down" => {
                if let (Some(f), Some(t)) = link {
                    self.links.remove(&(f, t));
                }
            }
            Some(EventKind::Trigger) => {
                if let Ok(n) = u32::try_from(e.node) {
                    self.triggered.insert(n);
                }
            }
            _ => {}
        }
    }

    /// The links up now, (from, to).
    #[cfg(test)]
    pub(crate) fn links(&self) -> impl Iterator<Item = &(u32, u32)> {
        self.links.iter()
    }

    /// Every message of the frame at t (s): the leader's full-layout η₀ and every vehicle's
    /// record (roster vehicle order, native layout). Clears the trigger markers it shows.
    pub(crate) fn frame(
        &mut self,
        t: f64,
        leader_eta: &[f64; 6],
        records: &[VehicleRecord],
    ) -> FrameMessages {
        let ns = log_time_ns(t);
        let mut transforms = vec![
            transform(ns, "world", "ned", [0.0; 3], WORLD_TO_NED),
            transform(
                ns,
                "ned",
                "vehicle_0",
                [leader_eta[0], leader_eta[1], leader_eta[2]],
                quaternion_zyx(leader_eta[3], leader_eta[4], leader_eta[5]),
            ),
        ];
        let mut positions: Vec<(u32, [f64; 3])> =
            vec![(0, [leader_eta[0], leader_eta[1], leader_eta[2]])];
        let mut vehicles = Vec::with_capacity(self.vehicles.len());
        for (v, rec) in self.vehicles.iter().zip(records) {
            let eta = v.kind.native_to_full(&rec.state.eta);
            let nu = v.kind.native_to_full(&rec.state.nu);
            transforms.push(transform(
                ns,
                "ned",
                &v.frame,
                [eta[0], eta[1], eta[2]],
                quaternion_zyx(eta[3], eta[4], eta[5]),
            ));
            positions.push((v.id, [eta[0], eta[1], eta[2]]));
            vehicles.push((
                pose_in_frame(ns, &eta),
                vehicle_state(t, v, &eta, &nu, leader_eta, rec),
            ));
        }
        let scene_changing = self.changing_entities(ns, leader_eta, &positions);
        self.triggered.clear();
        FrameMessages {
            ns,
            leader_pose: pose_in_frame(ns, leader_eta),
            vehicles,
            transforms: FrameTransforms { transforms },
            scene_changing,
        }
    }

    /// The entities of every frame, without their timestamp (see [`SceneState::scene_update`]).
    pub(crate) fn fixed_entities(&self) -> &[SceneEntity] {
        &self.fixed
    }

    /// `/scene` at log time `ns`: the fixed entities stamped `ns`, then the frame's changing ones.
    pub(crate) fn scene_update(&self, ns: u64, changing: Vec<SceneEntity>) -> SceneUpdate {
        let mut entities = Vec::with_capacity(self.fixed.len() + changing.len());
        entities.extend(self.fixed.iter().map(|e| SceneEntity {
            timestamp: Some(stamp(ns)),
            ..e.clone()
        }));
        entities.extend(changing);
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    fn changing_entities(
        &self,
        ns: u64,
        leader_eta: &[f64; 6],
        positions: &[(u32, [f64; 3])],
    ) -> Vec<SceneEntity> {
        let entity = |frame: &str, id: String| SceneEntity {
            timestamp: Some(stamp(ns)),
            frame_id: frame.into(),
            id,
            frame_locked: true,
            ..Default::default()
        };
        let mut entities = Vec::with_capacity(self.triggered.len() + 2);
        // The formation slots p₀ + h_i, in NED.
        let mut slots = entity("ned", "slots".into());
        for v in &self.vehicles {
            if let Some(h) = v.offset {
                slots.spheres.push(SpherePrimitive {
                    pose: Some(pose_of(
                        [
                            leader_eta[0] + h[0],
                            leader_eta[1] + h[1],
                            leader_eta[2] + h[2],
                        ],
                        IDENTITY,
                    )),
                    size: Some(vec3(0.6, 0.6, 0.6)),
                    color: color(0.9, 0.9, 0.9, 0.35),
                });
            }
        }
        entities.push(slots);
        // The links up, sender → receiver.
        let at = |id: u32| positions.iter().find(|(i, _)| *i == id).map(|(_, p)| *p);
        let mut links = entity("ned", "links".into());
        let mut points = Vec::with_capacity(2 * self.links.len());
        for (from, to) in &self.links {
            if let (Some(a), Some(b)) = (at(*from), at(*to)) {
                points.push(Point3 {
                    x: a[0],
                    y: a[1],
                    z: a[2],
                });
                points.push(Point3 {
                    x: b[0],
                    y: b[1],
                    z: b[2],
                });
            }
        }
        links.lines.push(LinePrimitive {
            r#type: line_primitive::Type::LineList as i32,
            pose: Some(pose_of([0.0; 3], IDENTITY)),
            thickness: 2.0,
            scale_invariant: true,
            points,
            color: color(0.3, 0.9, 0.9, 0.6),
            ..Default::default()
        });
        entities.push(links);
        // A marker on whoever triggered since the last frame.
        for id in &self.triggered {
            let frame = if *id == 0 {
                "vehicle_0".to_string()
            } else {
                match self.vehicles.iter().find(|v| v.id == *id) {
                    Some(v) => v.frame.clone(),
                    None => continue,
                }
            };
            let mut e = entity(&frame, format!("trigger/{id}"));
            e.lifetime = Some(Duration::new(0, TRIGGER_MARKER_NS as u32));
            e.spheres.push(SpherePrimitive {
                pose: Some(pose_of([0.0; 3], IDENTITY)),
                size: Some(vec3(3.0, 3.0, 3.0)),
                color: color(1.0, 0.9, 0.1, 0.45),
            });
            entities.push(e);
        }
        entities
    }
}

/// The leader's arrow and every vehicle's shape and name, each in its own frame, timestamp left
/// out ([`SceneState::fixed_entities`]).
fn fixed_entities(leader_name: &str, vehicles: &[SceneVehicle]) -> Vec<SceneEntity> {
    let entity = |frame: &str, id: String| SceneEntity {
        frame_id: frame.into(),
        id,
        frame_locked: true,
        ..Default::default()
    };
    let mut entities = Vec::with_capacity(vehicles.len() + 1);
    // The leader's reference: an arrow along its heading.
    let mut leader = entity("vehicle_0", "vehicle/0".into());
    leader.arrows.push(ArrowPrimitive {
        pose: Some(pose_of([0.0; 3], IDENTITY)),
        shaft_length: 2.0,
        shaft_diameter: 0.25,
        head_length: 0.8,
        head_diameter: 0.6,
        color: color(0.2, 0.8, 0.3, 1.0),
    });
    leader.texts.push(label(leader_name));
    entities.push(leader);
    for v in vehicles {
        let mut e = entity(&v.frame, format!("vehicle/{}", v.id));
        match v.kind {
            // Otter-sized hull: 2 m × 1.08 m, 0.4 m tall, sitting on the surface.
            VehicleKind::Usv => e.cubes.push(CubePrimitive {
                pose: Some(pose_of([0.0, 0.0, -0.1], IDENTITY)),
                size: Some(vec3(2.0, 1.08, 0.4)),
                color: color(0.95, 0.55, 0.1, 1.0),
            }),
            // REMUS-100-sized torpedo, 1.6 m long, 0.19 m across, along the body x axis (the
            // cylinder's axis is its z: a quarter turn about y).
            VehicleKind::Auv => e.cylinders.push(CylinderPrimitive {
                pose: Some(pose_of(
                    [0.0; 3],
                    [
                        0.0,
                        std::f64::consts::FRAC_1_SQRT_2,
                        0.0,
                        std::f64::consts::FRAC_1_SQRT_2,
                    ],
                )),
                size: Some(vec3(0.3, 0.3, 1.6)),
                bottom_scale: 1.0,
                top_scale: 0.6,
                color: color(0.2, 0.5, 0.95, 1.0),
            }),
        }
        e.texts.push(label(&v.name));
        entities.push(e);
    }
    entities
}

fn scene_vehicle(n: &Member) -> SceneVehicle {
    SceneVehicle {
        id: n.id,
        kind: n.kind,
        name: n.name.clone(),
        offset: n.offset_ned_m,
        frame: format!("vehicle_{}", n.id),
    }
}

fn label(text: &str) -> TextPrimitive {
    TextPrimitive {
        pose: Some(pose_of([0.0, 0.0, -1.5], IDENTITY)),
        billboard: true,
        font_size: 14.0,
        scale_invariant: true,
        color: color(1.0, 1.0, 1.0, 1.0),
        text: text.into(),
    }
}

fn transform(
    ns: u64,
    parent: &str,
    child: &str,
    translation: [f64; 3],
    rotation: [f64; 4],
) -> FrameTransform {
    FrameTransform {
        timestamp: Some(stamp(ns)),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(vec3(translation[0], translation[1], translation[2])),
        rotation: Some(quat(rotation)),
    }
}

fn vehicle_state(
    t: f64,
    v: &SceneVehicle,
    eta: &[f64; 6],
    nu: &[f64; 6],
    leader_eta: &[f64; 6],
    rec: &VehicleRecord,
) -> ShoalVehicleState {
    let dof = v.kind.dof();
    let tel = &rec.telemetry;
    // The true error the metrics use (docs/design.md §4): ‖p_i − p₀ − h_i‖.
    let err_m = v.offset.map(|h| {
        let d = [
            eta[0] - leader_eta[0] - h[0],
            eta[1] - leader_eta[1] - h[1],
            eta[2] - leader_eta[2] - h[2],
        ];
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    });
    let controller = match tel.kind {
        TELEMETRY_NONE => "none",
        TELEMETRY_WAITING => "waiting",
        TELEMETRY_DAFTC => "daftc",
        _ => "unknown",
    };
    let has = tel.kind != TELEMETRY_NONE;
    let opt = |x: f64| has.then_some(x);
    ShoalVehicleState {
        t,
        id: v.id,
        nu: nu.to_vec(),
        speed_mps: (nu[0] * nu[0] + nu[1] * nu[1] + nu[2] * nu[2]).sqrt(),
        err_m,
        tau: rec.tau[..dof].to_vec(),
        tau_act: rec.tau_act[..dof].to_vec(),
        controller: controller.into(),
        triggered: tel.triggered != 0,
        sigma: opt(tel.sigma),
        xi_sq: opt(tel.xi_sq),
        s_norm: opt(tel.s_norm),
        w_hat_norm: opt(tel.w_hat_norm),
        lambda_hat: if has {
            tel.lambda_hat[..dof].to_vec()
        } else {
            Vec::new()
        },
        bhat: if has {
            tel.bhat[..dof].to_vec()
        } else {
            Vec::new()
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_of_yaw_only_is_a_rotation_about_z() {
        let [x, y, z, w] = quaternion_zyx(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!(x.abs() < 1e-15 && y.abs() < 1e-15);
        assert!((z - w).abs() < 1e-15 && (z * z + w * w - 1.0).abs() < 1e-15);
    }

    #[test]
    fn links_come_up_with_a_delivery_and_go_down_with_a_link_down_loss() {
        let roster = Roster {
            members: Vec::new(),
        };
        let mut s = SceneState::new(&roster);
        s.event(&Event::new(1, EventKind::Delivery).node(2).link(1, 2));
        s.event(&Event::new(1, EventKind::Delivery).node(3).link(0, 3));
        s.event(&Event::new(2, EventKind::Loss).link(0, 3).detail("random"));
        assert_eq!(s.links().copied().collect::<Vec<_>>(), [(0, 3), (1, 2)]);
        s.event(
            &Event::new(3, EventKind::Loss)
                .link(0, 3)
                .detail("link_down"),
        );
        assert_eq!(s.links().copied().collect::<Vec<_>>(), [(1, 2)]);
    }

    #[test]
    fn time_base_is_simulated_time_in_ns() {
        assert_eq!(log_time_ns(0.0), 0);
        assert_eq!(log_time_ns(1.25), 1_250_000_000);
        assert_eq!(log_time_ns(-1.0), 0);
        let s = stamp(3_000_000_007);
        assert_eq!((s.sec(), s.nsec()), (3, 7));
    }
}
