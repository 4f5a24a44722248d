//! The leader's kinematic reference (node 0): η₀(t), η̇₀(t), η̈₀(t) in closed form
//! (docs/design.md §4.4, §5.14), with the heading ψ₀ along the path tangent. The sine's ψ₀ is a
//! plain atan2(ẏ, ẋ), never unwrapped: it is continuous because ẋ = V > 0 keeps it inside
//! (−π/2, π/2). The line's is the configured heading as given. The circle's (polar angle + π/2)
//! grows without bound and the waypoints' accumulates the signed turn of every corner: both are
//! unwrapped. ψ̇₀ and ψ̈₀ are analytic throughout.

use std::f64::consts::FRAC_PI_2;

use serde::{Deserialize, Serialize};
use shoal_protocol::Dof6;

/// The leader path. Planar; the leader is a surface vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LeaderPath {
    /// x = x_s + V·t, y = y_s + A·sin(ωt) (paper eq. 43 with the defaults).
    Sine {
        /// V, the constant speed along x, m/s (> 0, which keeps ψ₀ continuous).
        speed_mps: f64,
        /// A, m.
        amplitude_m: f64,
        /// ω, rad/s.
        omega_radps: f64,
        /// (x_s, y_s, z₀), NED, m; z₀ is held.
        start_ned_m: [f64; 3],
    },
    /// Straight line from `start_ned_m` along `heading_rad` at `speed_mps`.
    Line {
        /// V, m/s.
        speed_mps: f64,
        /// h, rad; also ψ₀, as given (not wrapped).
        heading_rad: f64,
        /// (x_s, y_s, z₀), NED, m; z₀ is held.
        start_ned_m: [f64; 3],
    },
    /// Circle around `center_ned_m`; the polar angle phase_rad + (speed/radius)·t grows with time.
    Circle {
        /// (x_c, y_c), NED, m.
        center_ned_m: [f64; 2],
        /// R, m.
        radius_m: f64,
        /// V, m/s; the polar rate is Ω = V/R.
        speed_mps: f64,
        /// φ_c, the polar angle at t = 0, rad (from +x towards +y).
        phase_rad: f64,
    },
    /// Straight legs between the points joined by circular fillets of `turn_radius_m`; after the
    /// last point the leader holds station there.
    Waypoints {
        /// p_0 … p_{n−1}, NED (x, y), m.
        points_ned_m: Vec<[f64; 2]>,
        /// V, m/s, along straights and arcs alike.
        speed_mps: f64,
        /// R_t, m: the largest fillet radius, shrunk where the legs are too short.
        turn_radius_m: f64,
    },
}

/// The leader's state at one instant, full 6-DOF layout. φ, θ and every rate of z, φ and θ are
/// 0; z is the start depth of a sine or line (0 in valid scenarios).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderState {
    /// η₀ = [x, y, z, 0, 0, ψ], m and rad.
    pub eta: Dof6,
    /// η̇₀, inertial, m/s and rad/s.
    pub eta_dot: Dof6,
    /// η̈₀, inertial, m/s² and rad/s².
    pub eta_ddot: Dof6,
}

impl LeaderState {
    /// The leader's body velocity ν₀ = J(η₀)⁻¹η̇₀ (surge along the path, no sway).
    pub fn body_velocity(&self) -> Dof6 {
        let psi = self.eta[5];
        let (s, c) = psi.sin_cos();
        let (xd, yd) = (self.eta_dot[0], self.eta_dot[1]);
        [
            xd * c + yd * s,
            -xd * s + yd * c,
            0.0,
            0.0,
            0.0,
            self.eta_dot[5],
        ]
    }
}

/// Position and its first two time derivatives of a planar path at one instant.
#[derive(Debug, Clone, Copy)]
struct Planar {
    p: [f64; 2],
    v: [f64; 2],
    a: [f64; 2],
}

/// The reference, ready to evaluate at any t (precomputed legs for waypoints).
#[derive(Debug, Clone)]
pub struct LeaderReference {
    path: LeaderPath,
    z: f64,
    legs: Vec<Leg>,
}

#[derive(Debug, Clone, Copy)]
enum Leg {
    Straight {
        start: [f64; 2],
        heading: f64,
        length: f64,
    },
    /// `sign` is +1 when ψ grows along the arc (a turn to starboard), −1 otherwise.
    Arc {
        center: [f64; 2],
        radius: f64,
        heading0: f64,
        sign: f64,
        length: f64,
    },
}

impl Leg {
    fn length(&self) -> f64 {
        match *self {
            Leg::Straight { length, .. } | Leg::Arc { length, .. } => length,
        }
    }
}

/// Wrap an angle to (−π, π] (docs/design.md §5.1): wrap(π) = wrap(−π) = π. Only differences of
/// angles are wrapped.
pub(crate) fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut w = a.rem_euclid(TAU);
    if w > PI {
        w -= TAU;
    }
    w
}

impl LeaderReference {
    /// The reference of `path` (waypoint legs and fillets precomputed here, once).
    pub fn new(path: LeaderPath) -> Self {
        let (z, legs) = match &path {
            LeaderPath::Sine { start_ned_m, .. } | LeaderPath::Line { start_ned_m, .. } => {
                (start_ned_m[2], Vec::new())
            }
            LeaderPath::Circle { .. } => (0.0, Vec::new()),
            LeaderPath::Waypoints {
                points_ned_m,
                turn_radius_m,
                ..
            } => (0.0, waypoint_legs(points_ned_m, *turn_radius_m)),
        };
        Self { path, z, legs }
    }

    /// η₀, η̇₀, η̈₀ at time t.
    pub fn state(&self, t: f64) -> LeaderState {
        let (pl, psi, psi_dot, psi_ddot) = match self.path {
            LeaderPath::Sine {
                speed_mps,
                amplitude_m,
                omega_radps,
                start_ned_m,
            } => {
                let (s, c) = (omega_radps * t).sin_cos();
                let w = omega_radps;
                let pl = Planar {
                    p: [
                        start_ned_m[0] + speed_mps * t,
                        start_ned_m[1] + amplitude_m * s,
                    ],
                    v: [speed_mps, amplitude_m * w * c],
                    a: [0.0, -amplitude_m * w * w * s],
                };
                // The jerk is needed only here: ψ̈ of a heading taken from the path's tangent.
                let jerk = [0.0, -amplitude_m * w * w * w * c];
                let (psi, psi_dot, psi_ddot) = tangent_heading(&pl, jerk);
                (pl, psi, psi_dot, psi_ddot)
            }
            LeaderPath::Line {
                speed_mps,
                heading_rad,
                start_ned_m,
            } => {
                let (s, c) = heading_rad.sin_cos();
                let pl = Planar {
                    p: [
                        start_ned_m[0] + speed_mps * t * c,
                        start_ned_m[1] + speed_mps * t * s,
                    ],
                    v: [speed_mps * c, speed_mps * s],
                    a: [0.0; 2],
                };
                (pl, heading_rad, 0.0, 0.0)
            }
            LeaderPath::Circle {
                center_ned_m,
                radius_m,
                speed_mps,
                phase_rad,
            } => {
                let w = speed_mps / radius_m;
                let ang = phase_rad + w * t;
                let (s, c) = ang.sin_cos();
                let pl = Planar {
                    p: [
                        center_ned_m[0] + radius_m * c,
                        center_ned_m[1] + radius_m * s,
                    ],
                    v: [-speed_mps * s, speed_mps * c],
                    a: [-speed_mps * w * c, -speed_mps * w * s],
                };
                // Unwrapped by construction: the tangent of a circle traversed with growing polar
                // angle points π/2 ahead of the radius.
                (pl, ang + FRAC_PI_2, w, 0.0)
            }
            LeaderPath::Waypoints {
                ref points_ned_m,
                speed_mps,
                ..
            } => self.waypoint_state(points_ned_m, speed_mps, t),
        };
        LeaderState {
            eta: [pl.p[0], pl.p[1], self.z, 0.0, 0.0, psi],
            eta_dot: [pl.v[0], pl.v[1], 0.0, 0.0, 0.0, psi_dot],
            eta_ddot: [pl.a[0], pl.a[1], 0.0, 0.0, 0.0, psi_ddot],
        }
    }

    fn waypoint_state(&self, points: &[[f64; 2]], speed: f64, t: f64) -> (Planar, f64, f64, f64) {
        let still = |p: [f64; 2], psi: f64| {
            (
                Planar {
                    p,
                    v: [0.0; 2],
                    a: [0.0; 2],
                },
                psi,
                0.0,
                0.0,
            )
        };
        let Some(first) = points.first() else {
            return still([0.0; 2], 0.0);
        };
        let Some(first_leg) = self.legs.first() else {
            return still(*first, 0.0);
        };
        let mut s = speed * t.max(0.0);
        for leg in &self.legs {
            if s <= leg.length() {
                return leg_state(leg, s, speed);
            }
            s -= leg.length();
        }
        // Past the last point: station keeping with the final heading.
        let last = self.legs.last().unwrap_or(first_leg);
        let (end, psi, _, _) = leg_state(last, last.length(), speed);
        still(end.p, psi)
    }
}

fn leg_state(leg: &Leg, s: f64, speed: f64) -> (Planar, f64, f64, f64) {
    match *leg {
        Leg::Straight { start, heading, .. } => {
            let (sn, cs) = heading.sin_cos();
            let pl = Planar {
                p: [start[0] + s * cs, start[1] + s * sn],
                v: [speed * cs, speed * sn],
                a: [0.0; 2],
            };
            (pl, heading, 0.0, 0.0)
        }
        Leg::Arc {
            center,
            radius,
            heading0,
            sign,
            ..
        } => {
            let psi = heading0 + sign * s / radius;
            let psi_dot = sign * speed / radius;
            let (sn, cs) = psi.sin_cos();
            // p(ψ) = C + sign·R·[sin ψ, −cos ψ]: the centre sits on the side the vehicle turns to.
            let p = [
                center[0] + sign * radius * sn,
                center[1] - sign * radius * cs,
            ];
            let v = [speed * cs, speed * sn];
            let a = [-speed * psi_dot * sn, speed * psi_dot * cs];
            (Planar { p, v, a }, psi, psi_dot, 0.0)
        }
    }
}

/// ψ = atan2(ẏ, ẋ) and its two derivatives for a path with ẋ > 0 (atan2 stays continuous
/// there); `jerk` is the path's third derivative.
fn tangent_heading(pl: &Planar, jerk: [f64; 2]) -> (f64, f64, f64) {
    let [xd, yd] = pl.v;
    let [xdd, ydd] = pl.a;
    let [xddd, yddd] = jerk;
    let num = xd * ydd - yd * xdd;
    let den = xd * xd + yd * yd;
    let psi_dot = num / den;
    let num_dot = xd * yddd - yd * xddd;
    let den_dot = 2.0 * (xd * xdd + yd * ydd);
    let psi_ddot = (num_dot * den - num * den_dot) / (den * den);
    (yd.atan2(xd), psi_dot, psi_ddot)
}

/// Straight legs joined by tangent circular fillets. A fillet is shrunk where the legs are too
/// short for `turn_radius` (it may use at most half of an inner leg); headings are unwrapped by
/// accumulating the signed turn at every corner.
fn waypoint_legs(points: &[[f64; 2]], turn_radius: f64) -> Vec<Leg> {
    let pts: Vec<[f64; 2]> = points.to_vec();
    let n = pts.len();
    if n < 2 {
        return Vec::new();
    }
    let seg = |i: usize| -> ([f64; 2], f64) {
        let d = [pts[i + 1][0] - pts[i][0], pts[i + 1][1] - pts[i][1]];
        let len = d[0].hypot(d[1]);
        (d, len)
    };
    // Unwrapped heading of every leg.
    let mut headings = Vec::with_capacity(n - 1);
    for i in 0..n - 1 {
        let (d, _) = seg(i);
        let raw = d[1].atan2(d[0]);
        let h = match headings.last() {
            None => raw,
            Some(&prev) => prev + wrap_angle(raw - prev),
        };
        headings.push(h);
    }
    // Tangent length at every interior corner.
    let mut tangent = vec![0.0; n];
    let mut radius = vec![0.0; n];
    for i in 1..n - 1 {
        let turn = headings[i] - headings[i - 1];
        let half_tan = (turn.abs() / 2.0).tan();
        if half_tan <= 1e-12 {
            continue;
        }
        let (_, len_in) = seg(i - 1);
        let (_, len_out) = seg(i);
        let avail_in = if i == 1 { len_in } else { len_in / 2.0 };
        let avail_out = if i == n - 2 { len_out } else { len_out / 2.0 };
        let r = turn_radius
            .min(avail_in / half_tan)
            .min(avail_out / half_tan);
        radius[i] = r;
        tangent[i] = r * half_tan;
    }
    let mut legs = Vec::new();
    for i in 0..n - 1 {
        let (d, len) = seg(i);
        if len <= 0.0 {
            continue;
        }
        let u = [d[0] / len, d[1] / len];
        let start = [pts[i][0] + u[0] * tangent[i], pts[i][1] + u[1] * tangent[i]];
        let straight = len - tangent[i] - tangent[i + 1];
        legs.push(Leg::Straight {
            start,
            heading: headings[i],
            length: straight.max(0.0),
        });
        // Only a corner has a radius: the last point's and a straight-through point's stay 0.
        if radius[i + 1] > 0.0 {
            let turn = headings[i + 1] - headings[i];
            let sign = turn.signum();
            let r = radius[i + 1];
            let t1 = [
                pts[i + 1][0] - u[0] * tangent[i + 1],
                pts[i + 1][1] - u[1] * tangent[i + 1],
            ];
            let (sn, cs) = headings[i].sin_cos();
            // Centre is a quarter turn from the heading, on the turning side.
            let center = [t1[0] - sign * r * sn, t1[1] + sign * r * cs];
            legs.push(Leg::Arc {
                center,
                radius: r,
                heading0: headings[i],
                sign,
                length: r * turn.abs(),
            });
        }
    }
    legs
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn finite_diff_check(r: &LeaderReference, t0: f64, t1: f64) {
        let h = 1e-5;
        let mut t = t0;
        while t < t1 {
            let s = r.state(t);
            let a = r.state(t - h);
            let b = r.state(t + h);
            for i in [0, 1, 5] {
                let d = (b.eta[i] - a.eta[i]) / (2.0 * h);
                let dd = (b.eta_dot[i] - a.eta_dot[i]) / (2.0 * h);
                assert!(
                    (d - s.eta_dot[i]).abs() < 1e-5,
                    "t={t} i={i} d={d} vs {}",
                    s.eta_dot[i]
                );
                assert!(
                    (dd - s.eta_ddot[i]).abs() < 1e-4,
                    "t={t} i={i} dd={dd} vs {}",
                    s.eta_ddot[i]
                );
            }
            t += 0.37;
        }
    }

    #[test]
    fn sine_matches_paper_eq_43_and_its_derivatives() {
        let r = LeaderReference::new(LeaderPath::Sine {
            speed_mps: 3.0,
            amplitude_m: 20.0,
            omega_radps: 0.1,
            start_ned_m: [0.0; 3],
        });
        let s = r.state(10.0);
        assert!((s.eta[0] - 30.0).abs() < 1e-12);
        assert!((s.eta[1] - 20.0 * 1.0f64.sin()).abs() < 1e-12);
        assert!((s.eta[5] - (2.0 * 1.0f64.cos()).atan2(3.0)).abs() < 1e-12);
        finite_diff_check(&r, 0.1, 200.0);
        let nu = s.body_velocity();
        assert!((nu[0] - (9.0 + 4.0 * 1.0f64.cos().powi(2)).sqrt()).abs() < 1e-12);
        assert!(nu[1].abs() < 1e-12);
    }

    #[test]
    fn a_line_runs_from_its_start_along_its_heading_at_its_speed() {
        let (heading, speed) = (0.3f64, 2.0);
        let r = LeaderReference::new(LeaderPath::Line {
            speed_mps: speed,
            heading_rad: heading,
            start_ned_m: [1.0, 2.0, 0.0],
        });
        let (s, c) = heading.sin_cos();
        let at = r.state(5.0);
        assert!((at.eta[0] - (1.0 + 10.0 * c)).abs() < 1e-12, "{:?}", at.eta);
        assert!((at.eta[1] - (2.0 + 10.0 * s)).abs() < 1e-12, "{:?}", at.eta);
        assert_eq!(at.eta[5], heading);
        assert!((at.eta_dot[0] - speed * c).abs() < 1e-12);
        assert!((at.eta_dot[1] - speed * s).abs() < 1e-12);
        assert_eq!((at.eta_ddot[0], at.eta_ddot[1]), (0.0, 0.0));
        finite_diff_check(&r, 0.1, 50.0);
    }

    #[test]
    fn a_two_point_path_is_one_straight_leg_and_a_fillet_pulls_towards_its_centre() {
        // Two points: one leg east at 2 m/s, then station at its end.
        let r = LeaderReference::new(LeaderPath::Waypoints {
            points_ned_m: vec![[0.0, 0.0], [0.0, 100.0]],
            speed_mps: 2.0,
            turn_radius_m: 10.0,
        });
        let at = r.state(5.0);
        assert!(
            at.eta[0].abs() < 1e-12 && (at.eta[1] - 10.0).abs() < 1e-12,
            "{:?}",
            at.eta
        );
        assert!((at.eta_dot[1] - 2.0).abs() < 1e-12, "{:?}", at.eta_dot);
        // North 100 m, then a left turn to west: the fillet of R = 10 runs from (90, 0) to
        // (100, −10) around (90, −10). Half-way along it (45 s to reach it, R·π/4 / V more) the
        // acceleration is V²/R = 0.4 m/s², pointing at the centre.
        let r = LeaderReference::new(LeaderPath::Waypoints {
            points_ned_m: vec![[0.0, 0.0], [100.0, 0.0], [100.0, -100.0]],
            speed_mps: 2.0,
            turn_radius_m: 10.0,
        });
        let at = r.state(45.0 + 10.0 * FRAC_PI_2 / 2.0 / 2.0);
        let to_centre = [90.0 - at.eta[0], -10.0 - at.eta[1]];
        assert!(
            (to_centre[0].hypot(to_centre[1]) - 10.0).abs() < 1e-9,
            "{:?}",
            at.eta
        );
        let a = [at.eta_ddot[0], at.eta_ddot[1]];
        assert!((a[0].hypot(a[1]) - 0.4).abs() < 1e-9, "{a:?}");
        assert!(
            (a[0] * to_centre[0] + a[1] * to_centre[1] - 0.4 * 10.0).abs() < 1e-9,
            "{a:?}"
        );
        finite_diff_check(&r, 0.05, 80.0);
    }

    /// Samples the path every 10 ms over [0, t_end]: the largest step between samples and the
    /// largest gap between the speed along the path and `speed`.
    fn walk(r: &LeaderReference, speed: f64, t_end: f64) -> (f64, f64) {
        let (mut step, mut speed_gap) = (0.0f64, 0.0f64);
        let mut prev = r.state(0.0);
        let mut t = 0.0;
        while t < t_end {
            t += 0.01;
            let s = r.state(t);
            step = step.max((s.eta[0] - prev.eta[0]).hypot(s.eta[1] - prev.eta[1]));
            speed_gap = speed_gap.max((s.eta_dot[0].hypot(s.eta_dot[1]) - speed).abs());
            prev = s;
        }
        (step, speed_gap)
    }

    #[test]
    fn short_legs_shrink_each_fillet_to_what_its_legs_leave_and_the_path_stays_continuous() {
        // Right-angle corners (tan of the half turn = 1) on legs of 4, 10, 10, 3 and 16 m, a
        // 100 m turn radius asked for: each fillet's tangent length is what its legs leave,
        // a first or last leg wholly, an inner leg half. Radii 4, 5, 1.5 and 1.5 m.
        let pts = vec![
            [0.0, 0.0],
            [4.0, 0.0],
            [4.0, 10.0],
            [14.0, 10.0],
            [14.0, 13.0],
            [30.0, 13.0],
        ];
        let r = LeaderReference::new(LeaderPath::Waypoints {
            points_ned_m: pts,
            speed_mps: 1.0,
            turn_radius_m: 100.0,
        });
        // The first fillet starts at t = 0 (its tangent takes the whole first leg); half-way
        // round it, after R·π/4 = π s, the acceleration is V²/R = 1/4.
        let a = r.state(PI).eta_ddot;
        assert!((a[0].hypot(a[1]) - 0.25).abs() < 1e-9, "{a:?}");
        // Path length: 43 m of polyline less (2 − π/2)·R at each fillet.
        let length = 43.0 - (2.0 - FRAC_PI_2) * (4.0 + 5.0 + 1.5 + 1.5);
        let (step, speed_gap) = walk(&r, 1.0, length - 0.01);
        assert!(step <= 0.01 + 1e-9, "a jump of {step} m");
        assert!(speed_gap < 1e-9, "speed off by {speed_gap}");
        let end = r.state(length + 1.0);
        assert!(
            (end.eta[0] - 30.0).abs() < 1e-9 && (end.eta[1] - 13.0).abs() < 1e-9,
            "{:?}",
            end.eta
        );
        finite_diff_check(&r, 0.05, length - 0.5);
    }

    #[test]
    fn a_single_corner_takes_either_whole_leg_and_its_radius_follows_the_half_turn() {
        // One 60° left turn (tan 30° = 0.577): a 100 m radius asked for, one leg 4 m and the
        // other 20 m. A path of one corner may use the whole of both legs, so the 4 m leg
        // takes the whole tangent: R = 4 / tan 30° = 6.93 m, whichever leg is the short one.
        let (s60, c60) = (PI / 3.0).sin_cos();
        let r_expected = 4.0 / (PI / 6.0).tan();
        for (first, last) in [(20.0, 4.0), (4.0, 20.0)] {
            let r = LeaderReference::new(LeaderPath::Waypoints {
                points_ned_m: vec![[0.0, 0.0], [first, 0.0], [first + last * c60, last * s60]],
                speed_mps: 1.0,
                turn_radius_m: 100.0,
            });
            // Half-way round the fillet: after the first leg's straight part (its length less
            // the 4 m tangent) and R·π/6 of arc, |a| = V²/R.
            let a = r.state(first - 4.0 + r_expected * PI / 6.0).eta_ddot;
            assert!(
                (a[0].hypot(a[1]) - 1.0 / r_expected).abs() < 1e-9,
                "legs {first}, {last}: {a:?}"
            );
        }
    }

    #[test]
    fn a_waypoint_on_a_straight_line_adds_no_fillet() {
        let r = LeaderReference::new(LeaderPath::Waypoints {
            points_ned_m: vec![[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [20.0, 10.0]],
            speed_mps: 2.0,
            turn_radius_m: 3.0,
        });
        // Straight through (10, 0) at 2 m/s: at 5 s exactly there, heading 0, no acceleration.
        let at = r.state(5.0);
        assert!(
            (at.eta[0] - 10.0).abs() < 1e-12 && at.eta[1].abs() < 1e-12,
            "{:?}",
            at.eta
        );
        assert!(
            at.eta_ddot.iter().all(|a| a.abs() < 1e-12),
            "{:?}",
            at.eta_ddot
        );
        let length = 30.0 - (2.0 - FRAC_PI_2) * 3.0;
        let (step, speed_gap) = walk(&r, 2.0, length / 2.0 - 0.01);
        assert!(
            step <= 0.02 + 1e-9 && speed_gap < 1e-9,
            "{step} {speed_gap}"
        );
    }

    #[test]
    fn circle_starts_at_origin_heading_north_and_heading_is_unwrapped() {
        let r = LeaderReference::new(LeaderPath::Circle {
            center_ned_m: [0.0, 50.0],
            radius_m: 50.0,
            speed_mps: 2.0,
            phase_rad: -FRAC_PI_2,
        });
        let s = r.state(0.0);
        assert!(s.eta[0].abs() < 1e-12 && s.eta[1].abs() < 1e-12);
        assert!(s.eta[5].abs() < 1e-12);
        assert!(s.eta_dot[0] > 1.99 && s.eta_dot[1].abs() < 1e-12);
        let lap = 2.0 * std::f64::consts::PI * 50.0 / 2.0;
        let later = r.state(2.0 * lap);
        assert!((later.eta[5] - 4.0 * std::f64::consts::PI).abs() < 1e-9);
        finite_diff_check(&r, 0.1, 300.0);
    }

    #[test]
    fn waypoints_are_continuous_and_hold_station_at_the_end() {
        let pts = vec![[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]];
        let r = LeaderReference::new(LeaderPath::Waypoints {
            points_ned_m: pts,
            speed_mps: 2.0,
            turn_radius_m: 20.0,
        });
        let mut prev = r.state(0.0);
        assert!(prev.eta[0].abs() < 1e-12 && prev.eta[1].abs() < 1e-12);
        let mut t = 0.01;
        while t < 200.0 {
            let s = r.state(t);
            let dp = (s.eta[0] - prev.eta[0]).hypot(s.eta[1] - prev.eta[1]);
            assert!(dp < 2.0 * 0.01 + 1e-9, "jump at t={t}: {dp}");
            assert!(
                (s.eta[5] - prev.eta[5]).abs() < 0.01 * 2.0 / 20.0 + 1e-9,
                "heading jump at t={t}"
            );
            let speed = s.eta_dot[0].hypot(s.eta_dot[1]);
            assert!((speed - 2.0).abs() < 1e-9 || speed == 0.0);
            prev = s;
            t += 0.01;
        }
        // North, then east, then south: two right turns of π/2 add up to ψ = π.
        let end = r.state(1000.0);
        assert!((end.eta[0]).abs() < 1e-9 && (end.eta[1] - 100.0).abs() < 1e-9);
        assert_eq!(end.eta_dot, [0.0; 6]);
        assert!(
            (end.eta[5] - std::f64::consts::PI).abs() < 1e-9,
            "final heading {}",
            end.eta[5]
        );
    }

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(0.1) - 0.1).abs() < 1e-15);
    }
}
