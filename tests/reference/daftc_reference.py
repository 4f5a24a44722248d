#!/usr/bin/env python3
"""Independent reference of one Shoal follower control step (python3 + numpy only).

Written from docs/design.md (§4.6-4.8, §4.12-4.13, §5) and docs/models.md, not from the Rust in
agents/src/. `agents/tests/reference.rs` writes a JSON case file (the follower's configuration,
per tick its own state and the deliveries, and the Rust outputs); this script replays the
inputs tick by tick and compares every output:

    python3 tests/reference/daftc_reference.py CASE.json [CASE.json ...]

It prints one line per case, `case <name>: <n> ticks agree, max rel diff <x>`, followed by a
coverage line (which branches the inputs excited), and exits 0; or it prints the first
disagreement (case, tick, field, index, rust value, python value) and exits 1. It also exits 1
when a case does not excite a branch its file lists under "require".

Places where docs/design.md was ambiguous and agents/src/ was read (and what was fixed in the
docs, each edit in §5):

1. §5.8 `delay_robust` pseudo-code had, before `term[i] = wrap(η[i] − ρ) if f ≥ 3`, a stray line
   `sum_eη[i] += wrap(η[i] − ρ) if f ≥ 3`, which read literally adds every angle term twice
   (once unclipped, once through clip(term)). follower.rs `delay_robust_error` adds only
   clip(term); the stray line (and an empty code block after the heartbeat paragraph) was
   removed from design.md.
2. §5.8 heartbeat: "t − t_last" did not say what t_last is; design.md now says it is the last
   sample's t_sent (= the t_k of the tick it was sent), which is what this file uses.

Agreement: |rust − python| <= REL_TOL·max(|rust|, |python|) + floor (see ABS_FLOOR and `close`);
integers (kind, triggered, seq, sample_seq, sender, hold, valid) must be equal.
"""

import json
import math
import sys

import numpy as np

TAU = 2.0 * math.pi
REL_TOL = 1e-9
# The absolute floor. Both sides compute in float64 but not in the same order (numpy's and
# nalgebra's matrix products, LU inverses, libm's exp/tanh/atan), so each result carries a rounding
# error of a few ulp *of the largest term that entered it*. Where terms cancel (an entry of τ, b̂
# or e_η passing through 0 while the others are large) an entry is small while its rounding error
# is not, and a purely relative test would fail on round-off alone. So an entry of a vector
# (τ, λ̂, b̂, a sample's η, η̇) gets a floor of ABS_FLOOR times the largest magnitude in that vector
# on that tick (at least 1), and a scalar (σ, ξ², ‖s‖, ‖Ŵ‖) the plain ABS_FLOOR: 1e-3 of the
# relative tolerance at the vector's scale, so it only admits round-off of cancelling terms.
ABS_FLOOR = 1e-12

# ---------------------------------------------------------------------------------------------
# §5.1 Conventions
# ---------------------------------------------------------------------------------------------

FULL_INDEX = {"usv": [0, 1, 5], "auv": [0, 1, 2, 3, 4, 5]}  # native i -> full index full[i]
HEADING_INDEX = {"usv": 2, "auv": 5}  # native index p of ψ (§5.8 crab guidance)


def is_angle(f):
    """§5.1: a full index f is an angle iff f >= 3."""
    return f >= 3


def wrap(a):
    """§5.1: wrap to (−π, π]: w = a.rem_euclid(2π); w − 2π if w > π else w."""
    w = math.fmod(a, TAU)  # rem_euclid: the truncated remainder, moved into [0, 2π)
    if w < 0.0:
        w += TAU
    if w > math.pi:
        w -= TAU
    return w


def tick_time(k, dt):
    """§5.1: t_k = k·dt, the product, never a running sum."""
    return float(k) * dt


def norm(v):
    """§5.1: Euclidean norm of a native vector."""
    return math.sqrt(float(np.dot(v, v)))


def scatter(native, kind):
    """§5.1: native layout -> full layout, unused slots 0."""
    full = np.zeros(6)
    for i, f in enumerate(FULL_INDEX[kind]):
        full[f] = native[i]
    return full


def pad6(native):
    """Telemetry and τ: native layout padded with zeros to six entries (§5.13)."""
    out = np.zeros(6)
    out[: len(native)] = native
    return out


# ---------------------------------------------------------------------------------------------
# §5.6 Kinematics J(η), J⁻¹(η), J̇ν  (docs/models.md §3)
# ---------------------------------------------------------------------------------------------

PITCH_SINGULARITY_EPS = 1e-9


def skew(a):
    """docs/models.md §3: S(a) with S(a)b = a × b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def rotation_zyx(phi, theta, psi):
    """§5.6 / models.md §3: R(φ, θ, ψ), zyx convention."""
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    spsi, cpsi = math.sin(psi), math.cos(psi)
    return np.array(
        [
            [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
            [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
            [-sth, cth * sphi, cth * cphi],
        ]
    )


def kinematics(kind, eta):
    """§5.6: J(η) and J⁻¹(η) (closed forms); raises on the AUV's pitch singularity."""
    if kind == "usv":
        s, c = math.sin(eta[2]), math.cos(eta[2])
        j = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return j, j.T.copy()
    phi, theta, psi = eta[3], eta[4], eta[5]
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    if abs(cth) < PITCH_SINGULARITY_EPS:
        raise ArithmeticError("pitch singularity")
    tth = sth / cth
    r = rotation_zyx(phi, theta, psi)
    t = np.array([[1.0, sphi * tth, cphi * tth], [0.0, cphi, -sphi], [0.0, sphi / cth, cphi / cth]])
    t_inv = np.array([[1.0, 0.0, -sth], [0.0, cphi, cth * sphi], [0.0, -sphi, cth * cphi]])
    j = np.zeros((6, 6))
    j_inv = np.zeros((6, 6))
    j[:3, :3], j[3:, 3:] = r, t
    j_inv[:3, :3], j_inv[3:, 3:] = r.T, t_inv
    return j, j_inv


def jdot_nu(kind, eta, nu):
    """§5.6: J̇(η)ν."""
    if kind == "usv":
        s, c = math.sin(eta[2]), math.cos(eta[2])
        u, v, r = nu
        return np.array([-r * (u * s + v * c), r * (u * c - v * s), 0.0])
    phi, theta, psi = eta[3], eta[4], eta[5]
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    if abs(cth) < PITCH_SINGULARITY_EPS:
        raise ArithmeticError("pitch singularity")
    tth = sth / cth
    nu1, omega = nu[:3], nu[3:]
    p, q, r = omega
    lin = rotation_zyx(phi, theta, psi) @ np.cross(omega, nu1)  # R·(ω × ν₁), Ṙ = R S(ω)
    a = q * sphi + r * cphi
    theta_dot = q * cphi - r * sphi
    phi_dot = p + tth * a
    sec2 = 1.0 / (cth * cth)
    return np.array(
        [
            lin[0],
            lin[1],
            lin[2],
            phi_dot * tth * theta_dot + theta_dot * a * sec2,
            -phi_dot * a,
            phi_dot * theta_dot / cth + theta_dot * a * sth * sec2,
        ]
    )


# ---------------------------------------------------------------------------------------------
# §5.10 The nominal model M̂, C(ν)ν, D(ν)ν, g(η)  (parameters: §5.10 / docs/models.md §5.1, §6.1)
# ---------------------------------------------------------------------------------------------

OTTER = dict(
    m=80.0,
    x_g=0.153125,
    y_g=0.0,
    I_z=16.0125,
    A=[5.28152100958, 82.5, 24.032421875],
    d_lin=[77.5544323484, 162.5, 40.044921875],
    d_quad=[0.0, 200.836894198, 450.658442299],
)

REMUS = dict(
    m=31.0293849758,
    W=304.398266613,
    r_g=[0.0, 0.0, 0.02],
    r_b=[0.0, 0.0, 0.0],
    I=[0.112016079763, 4.02776931678, 4.02776931678],
    A=[0.838908593338, 29.4376366157, 29.4376366157, 0.0336048239288, 3.42621011472, 3.42621011472],
    d_lin=[1.59341467846, 3.02335107958, 3.02335107958, 0.588519364914, 10.7872672433, 7.45397943151],
    d_quad=[6.10891016711, 186.788207175, 186.788207175, 0.0, 23.9088905185, 23.9088905185],
)


def sym(a):
    """§5.10: sym(A) = (A + Aᵀ)/2."""
    return (a + a.T) / 2.0


class NominalModel:
    """§5.10: the controller's nominal model, inertia scaled by 1 + e; D and g unscaled; B = W."""

    def __init__(self, kind, e):
        self.kind = kind
        scale = 1.0 + e
        if kind == "usv":
            p = OTTER
            m, xg, yg = p["m"], p["x_g"], p["y_g"]
            m_rb = sym(np.array([[m, 0.0, -m * yg], [0.0, m, m * xg], [-m * yg, m * xg, p["I_z"]]]))
            m_a = np.diag(p["A"])
        else:
            p = REMUS
            h = np.eye(6)
            h[:3, 3:] = skew(p["r_g"]).T  # H(r) = [[I₃, S(r)ᵀ], [0, I₃]]
            m_cg = np.diag([p["m"], p["m"], p["m"]] + p["I"])
            m_rb = sym(h.T @ m_cg @ h)
            m_a = np.diag(p["A"])
        self.params = p
        self.m_rb = scale * m_rb  # M_RB and M_A each multiplied by (1 + e)
        self.m_a = scale * m_a
        self.a = np.diag(self.m_a).copy()  # the scaled added-mass diagonal a[0..N-1]
        self.m_hat = self.m_rb + self.m_a  # M̂ = (1 + e)(M_RB + M_A)
        self.m_hat_inv = np.linalg.inv(m_rb + m_a) / scale  # the unscaled M⁻¹ divided by (1 + e)
        self.d_lin = np.array(p["d_lin"])
        self.d_quad = np.array(p["d_quad"])

    @staticmethod
    def m2c3_nu(mm, nu):
        """§5.10 USV: m2c3(M, ν)·ν = [−a·r, b·r, a·u − b·v], a = M[1,1]v + M[1,2]r, b = M[0,0]u."""
        u, v, r = nu
        a = mm[1, 1] * v + mm[1, 2] * r
        b = mm[0, 0] * u
        return np.array([-a * r, b * r, a * u - b * v])

    def coriolis_nu(self, nu):
        """§5.10: C(ν)ν = C_RB(ν)ν + C_A(ν)ν with the scaled matrices."""
        if self.kind == "usv":
            return self.m2c3_nu(self.m_rb, nu) + self.m2c3_nu(self.m_a, nu)
        nu1, nu2 = nu[:3], nu[3:]
        ab = self.m_rb @ nu
        alpha, beta = ab[:3], ab[3:]
        c_rb = np.concatenate([np.cross(nu2, alpha), np.cross(nu1, alpha) + np.cross(nu2, beta)])
        a = self.a
        u, v, w, p, q, r = nu
        c_a = np.array(
            [
                0.0,
                -a[2] * w * p,
                a[1] * v * p,
                (a[2] - a[1]) * v * w + (a[5] - a[4]) * q * r,
                (a[3] - a[5]) * p * r,
                (a[4] - a[3]) * p * q,
            ]
        )
        return c_rb + c_a

    def damping_nu(self, nu):
        """§5.10: D(ν)ν = d_lin·ν + d_quad·|ν|·ν per DOF."""
        return self.d_lin * nu + self.d_quad * np.abs(nu) * nu

    def restoring(self, eta):
        """§5.10: g(η); 0 for the Otter; for the REMUS 100 with B = W (nominal)."""
        n = len(eta)
        if self.kind == "usv":
            return np.zeros(n)
        p = self.params
        w_ = p["W"]
        b_ = w_  # nominal: B = W exactly
        xg, yg, zg = p["r_g"]
        xb, yb, zb = p["r_b"]
        x_m, y_m, z_m = xg * w_ - xb * b_, yg * w_ - yb * b_, zg * w_ - zb * b_
        phi, theta = eta[3], eta[4]
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(theta), math.cos(theta)
        return np.array(
            [
                (w_ - b_) * sth,
                -(w_ - b_) * cth * sphi,
                -(w_ - b_) * cth * cphi,
                -y_m * cth * cphi + z_m * cth * sphi,
                z_m * sth + x_m * cth * cphi,
                -x_m * cth * sphi - y_m * sth,
            ]
        )


# ---------------------------------------------------------------------------------------------
# §5.7 Reconstructions: the leader hold and the three sample holds
# ---------------------------------------------------------------------------------------------


class Estimate:
    """A leader estimate L (full layout) with its valid flag."""

    def __init__(self, d=None):
        if d is None:
            self.valid, self.t_origin = False, 0.0
            self.eta = self.eta_dot = self.eta_ddot = np.zeros(6)
        else:
            self.valid = d["valid"] != 0
            self.t_origin = d["t_origin"]
            self.eta = np.array(d["eta"], dtype=float)
            self.eta_dot = np.array(d["eta_dot"], dtype=float)
            self.eta_ddot = np.array(d["eta_ddot"], dtype=float)


class Sample:
    """A state sample S (full layout), as sent and as delivered."""

    def __init__(self, d):
        self.sender = d["sender"]
        self.hold = d["hold"]
        self.seq = d["seq"]
        self.t_sent = d["t_sent"]
        self.eta = np.array(d["eta"], dtype=float)
        self.eta_dot = np.array(d["eta_dot"], dtype=float)
        self.leader = Estimate(d["leader"])


HOLD_CODE = {"Zoh": 0, "Predictive": 1, "Formation": 2}


def extrapolate_leader(est, t):
    """§5.7 second-order hold: η̂₀ = η + η̇Δ + ½η̈Δ², η̂̇₀ = η̇ + η̈Δ, η̂̈₀ = η̈, Δ = t − t_origin."""
    d = t - est.t_origin
    eta = np.array([est.eta[f] + est.eta_dot[f] * d + 0.5 * est.eta_ddot[f] * d * d for f in range(6)])
    eta_dot = np.array([est.eta_dot[f] + est.eta_ddot[f] * d for f in range(6)])
    return eta, eta_dot, est.eta_ddot.copy()


def reconstruct(s, t):
    """§5.7: what receivers of S (and its sender) believe the sender's state is at t, with S's hold."""
    if s.hold == 1:  # predictive: first-order extrapolation, angles unwrapped
        eta = np.array([s.eta[f] + s.eta_dot[f] * (t - s.t_sent) for f in range(6)])
        return eta, s.eta_dot.copy(), np.zeros(6)
    if s.hold == 2 and s.leader.valid:  # formation, with the leader estimate S carries
        now = extrapolate_leader(s.leader, t)
        then = extrapolate_leader(s.leader, s.t_sent)
        eta, eta_dot = np.zeros(6), np.zeros(6)
        for f in range(6):
            e_f = s.eta[f] - then[0][f]
            if is_angle(f):
                e_f = wrap(e_f)
            eta[f] = now[0][f] + e_f
            eta_dot[f] = now[1][f] + (s.eta_dot[f] - then[1][f])
        return eta, eta_dot, now[2].copy()
    # zoh: code 0, an unknown code, or formation without a valid carried estimate
    return s.eta.copy(), s.eta_dot.copy(), np.zeros(6)


# ---------------------------------------------------------------------------------------------
# §5.8 Formation error (eq. 13 and the consensus forms) and crab guidance (§4.13)
# ---------------------------------------------------------------------------------------------


def error_against(ell, eta, eta_dot, delta_i, full):
    """§5.8 error_against(ℓ): e_η, e_v, η̈_d against one leader reconstruction ℓ."""
    n = len(full)
    e_eta, e_v, eta_dd = np.zeros(n), np.zeros(n), np.zeros(n)
    for i, f in enumerate(full):
        if is_angle(f):
            e_eta[i] = wrap(eta[i] - ell[0][f])
        else:
            e_eta[i] = eta[i] - ell[0][f] - delta_i[f]
        e_v[i] = eta_dot[i] - ell[1][f]
        eta_dd[i] = ell[2][f]
    return e_eta, e_v, eta_dd


def clip_position(term, full, bound):
    """§5.8 clip(term): the position part shortened to at most R, direction kept; angles untouched."""
    term = term.copy()
    length = math.sqrt(sum(term[i] * term[i] for i, f in enumerate(full) if f < 3))
    if length > bound:
        scale = bound / length
        for i, f in enumerate(full):
            if f < 3:
                term[i] *= scale
    return term


def ilos_crab_turn(err, psi, y_int, p, dt):
    """§5.8 crab guidance (§4.13, ILOS): turns e_η[p], e_v[p]; returns the new y_int."""
    delta, kappa = 5.0, 1.25
    e_eta, e_v, _ = err
    psi_r = psi - e_eta[p]
    y_e = -math.sin(psi_r) * e_eta[0] + math.cos(psi_r) * e_eta[1]
    y_e_dot = -math.sin(psi_r) * e_v[0] + math.cos(psi_r) * e_v[1]
    a = y_e + kappa * y_int
    den = a * a + delta * delta
    y_int_dot = delta * y_e / den
    beta = -math.atan(a / delta)
    beta_dot = -delta * (y_e_dot + kappa * y_int_dot) / den
    e_eta[p] = wrap(e_eta[p] - beta)
    e_v[p] = e_v[p] - beta_dot
    return y_int + dt * y_int_dot


# ---------------------------------------------------------------------------------------------
# §5.9 Controller step (eq. 18, 24, 26 and the corrected eq. 25) with §4.12's auxiliary system
# ---------------------------------------------------------------------------------------------

RBF_SCALES = {  # §5.2: s_e (e_η), s_v (e_v), s_ν (ν)
    "usv": ([10.0, 10.0, 0.5], [2.0, 2.0, 0.5], [4.0, 2.0, 0.5]),
    "auv": (
        [10.0, 10.0, 10.0, 0.5, 0.5, 0.5],
        [2.0, 2.0, 2.0, 0.5, 0.5, 0.5],
        [4.0, 2.0, 2.0, 0.5, 0.5, 0.5],
    ),
}


def rbf_centres(m):
    """§5.3: c_j = −1 + 2j/(m − 1), j = 0 … m − 1; c_0 = 0 when m = 1."""
    if m == 1:
        return [0.0]
    return [-1.0 + 2.0 * j / (m - 1) for j in range(m)]


def sliding_surface(e_eta, e_v, k):
    """Eq. 18 (§5.9 step 1): s = e_v + K·e_η."""
    return e_v + k * e_eta


def rbf_basis(e_eta, e_v, nu, scales, centres, width):
    """§5.9 step 2: Φ = [1, exp(−‖Z − c_j𝟙‖²/(2b²))], Z = [e_η/s_e, e_v/s_v, ν/s_ν]."""
    s_e, s_v, s_nu = scales
    zz, zsum = 0.0, 0.0
    for i in range(len(e_eta)):
        for q in (e_eta[i] / s_e[i], e_v[i] / s_v[i], nu[i] / s_nu[i]):
            zz += q * q
            zsum += q
    dim = float(3 * len(e_eta))
    phi = [1.0]
    for c in centres:
        d2 = max(0.0, zz - 2.0 * c * zsum + c * c * dim)
        phi.append(math.exp(-d2 / (2.0 * width * width)))
    return np.array(phi)


def feedforward(mode, model, eta, nu, j, e_v, eta_dd, k):
    """§5.9 step 3: f_ff = f̂ − η̈_d + K·e_v, f̂ = J·(M̂⁻¹·(−Cν − Dν − g)) + J̇ν (nominal); or 0."""
    if mode == "None":
        return np.zeros(len(nu))
    forces = -model.coriolis_nu(nu) - model.damping_nu(nu) - model.restoring(eta)
    f_hat = j @ (model.m_hat_inv @ forces) + jdot_nu(model.kind, eta, nu)
    return f_hat - eta_dd + k * e_v


class Controller:
    """§5.3 controller state (Ŵ, λ̂, ζ) and §5.9 controller_step."""

    def __init__(self, cfg, kind):
        g = cfg["gains"]
        self.g = g
        self.kind = kind
        self.n = len(FULL_INDEX[kind])
        self.dt = cfg["dt"]
        self.model = NominalModel(kind, cfg["nominal_model_error"])
        self.scales = RBF_SCALES[kind]
        self.centres = rbf_centres(g["rbf_neurons"])
        self.ff = cfg["feedforward"]
        tm = cfg["tau_max"]
        self.tau_max = None if tm is None else list(tm)
        self.w_hat = np.zeros((self.n, g["rbf_neurons"] + 1))
        self.lam = np.ones(self.n)
        self.zeta = np.zeros(self.n)
        self.cov = dict(gate_open=0, gate_closed=0, saturated=0, unsaturated=0, proj=0, coupled=0)

    def clamp_tau(self, x, i):
        """§5.9 step 4: clamp to ±τ_max[i]; a channel past the list's end is unclamped."""
        if self.tau_max is None or i >= len(self.tau_max):
            return x
        return min(max(x, -self.tau_max[i]), self.tau_max[i])

    def saturate(self, tau_c):
        """§5.9 step 4, coupled saturation (§4.12): the channel furthest beyond its limit
        (|τ_i|/τ_max,i) is clamped, every channel not clamped gets back exactly its demanded
        acceleration a = M̂⁻¹Λ̂τ_c with the clamped ones applying their limit, and the next
        channel beyond its limit is clamped, until none is."""
        n, m, lam = self.n, self.model.m_hat, self.lam
        lim = [self.tau_max[i] if i < len(self.tau_max) else math.inf for i in range(n)]
        clamped = [False] * n

        def furthest(tau):
            beyond = [i for i in range(n) if not clamped[i] and abs(tau[i]) > lim[i]]
            return max(beyond, key=lambda i: abs(tau[i]) / lim[i]) if beyond else None

        nxt = furthest(tau_c)
        tau = tau_c.copy()
        if nxt is None:
            return tau
        accel = self.model.m_hat_inv @ (tau_c * lam)
        while nxt is not None:
            clamped[nxt] = True
            tau[nxt] = self.clamp_tau(tau[nxt], nxt)
            s_ix = [i for i in range(n) if clamped[i]]
            f_ix = [i for i in range(n) if not clamped[i]]
            if not f_ix:
                break
            # Rows S of M̂a = Λ̂τ give the clamped channels' accelerations; rows F the free forces.
            a_s = np.linalg.solve(m[np.ix_(s_ix, s_ix)], tau[s_ix] * lam[s_ix] - m[np.ix_(s_ix, f_ix)] @ accel[f_ix])
            f_f = m[np.ix_(f_ix, f_ix)] @ accel[f_ix] + m[np.ix_(f_ix, s_ix)] @ a_s
            tau[f_ix] = f_f / lam[f_ix]
            self.cov["coupled"] += 1
            nxt = furthest(tau)
        return tau

    def step(self, eta, nu, j, j_inv, err):
        g, dt, n, model = self.g, self.dt, self.n, self.model
        e_eta, e_v, eta_dd = err
        # 1. Sliding surface (eq. 18) and the compensated error z = s − ζ (§4.12)
        s = sliding_surface(e_eta, e_v, g["k"])
        z = s - self.zeta
        # 2. RBF basis and the network output, with Ŵ before this tick's update
        phi = rbf_basis(e_eta, e_v, nu, self.scales, self.centres, g["rbf_width"])
        w_phi = self.w_hat @ phi
        # 3. Feed-forward
        f_ff = feedforward(self.ff, model, eta, nu, j, e_v, eta_dd, g["k"])
        # 4. Control law (eq. 24), G⁻¹ = M̂ J⁻¹; the demand τ_c and the applied τ
        u = -w_phi - f_ff - g["k_s"] * s - g["k_r"] * np.tanh(z / g["epsilon"])
        tau_c = (model.m_hat @ (j_inv @ u)) / self.lam
        tau = tau_c.copy()
        taken = None
        if self.tau_max is not None:
            tau = self.saturate(tau_c)
            taken = j @ (model.m_hat_inv @ ((tau - tau_c) * self.lam))  # Ĝ Λ̂ Δτ, λ̂ before update
            self.cov["saturated" if np.any(tau != tau_c) else "unsaturated"] += 1
        # 5. Compensation estimate b̂ = G⁻¹ŴΦ, before the update
        b_hat = model.m_hat @ (j_inv @ w_phi)
        # 6. Ŵ law (eq. 26, on z): leakage scale, then the rank-1 update; then Proj (§4.12)
        self.w_hat = (1.0 - dt * g["gamma_w"] * g["sigma_w"]) * self.w_hat
        self.w_hat = self.w_hat + (dt * g["gamma_w"]) * np.outer(z, phi)
        if self.tau_max is not None:
            b_new = model.m_hat @ (j_inv @ (self.w_hat @ phi))
            e = np.array([b_new[i] - self.clamp_tau(b_new[i], i) for i in range(n)])
            if np.any(e != 0.0):
                self.w_hat = self.w_hat - np.outer(j @ (model.m_hat_inv @ e), phi) / float(np.dot(phi, phi))
                self.cov["proj"] += 1
        # 7. Λ̂ law (corrected eq. 25, on z): gated on ‖s‖, ‖e_v‖, ‖K e_η‖; projected on [λ_min, 1]
        gts = model.m_hat_inv @ (j.T @ z)
        d = g["lambda_deadzone"]
        learn = (d > norm(s)) and (d > norm(e_v)) and (d > norm(g["k"] * e_eta))
        self.cov["gate_open" if learn else "gate_closed"] += 1
        for kk in range(n):
            grad = tau[kk] * gts[kk] if learn else 0.0
            lam = self.lam[kk] + dt * g["gamma_lambda"] * (grad - g["sigma_lambda"] * (self.lam[kk] - 1.0))
            self.lam[kk] = min(max(lam, g["lambda_min"]), 1.0)
        # 8. Auxiliary system ζ̇ = −K_s ζ + Ĝ Λ̂ Δτ (only with τ_max), ζ before the update
        if self.tau_max is not None:
            self.zeta = self.zeta + dt * (taken - g["k_s"] * self.zeta)
        return tau, s, z, b_hat


# ---------------------------------------------------------------------------------------------
# §5.11 Event trigger (eq. 15-17) and its baselines
# ---------------------------------------------------------------------------------------------


def weighted_gap(eta_full, eta_dot_full, rec, w, full):
    """§5.11 ξ² = Σ_f w[f]·d_f² + w[6+f]·v_f², over the vehicle's own full indices."""
    xi_sq = 0.0
    for f in full:
        d = eta_full[f] - rec[0][f]
        if f >= 3:
            d = wrap(d)
        v = eta_dot_full[f] - rec[1][f]
        xi_sq += w[f] * d * d + w[6 + f] * v * v
    return xi_sq


class Trigger:
    """§5.11 trigger_step(k, ξ², ‖z‖²): dynamic (eq. 16-17), static or periodic."""

    def __init__(self, rule, dt):
        (self.kind, self.p), = rule.items()
        self.dt = dt
        self.started = False
        self.sigma = {"Dynamic": lambda: self.p["sigma0"], "Static": lambda: self.p["threshold"]}.get(
            self.kind, lambda: 0.0
        )()

    def step(self, k, xi_sq, z_sq):
        sigma_used = self.sigma
        first = not self.started
        self.started = True
        if self.kind == "Dynamic":  # eq. 17, one explicit Euler step, floored; eq. 16 uses σ_used
            p = self.p
            self.sigma = max(
                p["sigma_min"],
                sigma_used + self.dt * (-p["alpha"] * sigma_used - p["beta"] * z_sq + p["gamma"]),
            )
            return first or xi_sq >= sigma_used, sigma_used
        if self.kind == "Static":
            return first or xi_sq >= self.p["threshold"], sigma_used
        period = max(1, self.p["period_ticks"])  # periodic: first at k = 0, no "first" rule
        return k % period == 0, sigma_used


# ---------------------------------------------------------------------------------------------
# §5.3-5.5, §5.12-5.13: the follower and one tick in order
# ---------------------------------------------------------------------------------------------


class Follower:
    def __init__(self, cfg):
        self.cfg = cfg
        self.kind = cfg["kind"]
        self.full = FULL_INDEX[self.kind]
        self.n = len(self.full)
        self.dt = cfg["dt"]
        self.id = cfg["id"]
        self.offsets = {nid: list(off) for nid, off in cfg["offsets"]}
        self.delta_i = list(cfg["offset_ned_m"]) + [0.0, 0.0, 0.0]  # δ_i = [h_i; 0]
        self.n_slots = 1 + max([nid for nid, _ in cfg["offsets"]] + [self.id])
        self.neighbours = [None] * self.n_slots
        self.leader = Estimate()
        self.leader_direct_t = None
        self.last_sample = None
        self.seq = 0
        self.y_int = 0.0
        self.ctrl = Controller(cfg, self.kind)
        self.trigger = Trigger(cfg["trigger"], self.dt)
        self.hold_code = HOLD_CODE[cfg["hold"]]
        self.cov = dict(waiting=0, clip=0, clip_own=0, heartbeat=0, triggers=0, nb_terms=0, stale=0)

    def delta_of(self, j):
        """§5.1: offset of node j as a full-layout δ (0 for the leader or an unknown id)."""
        return list(self.offsets.get(j, [0.0, 0.0, 0.0])) + [0.0, 0.0, 0.0]

    def ingest(self, deliveries):
        """§5.5: freshest leader estimate, direct-leader time, latest sample per neighbour."""
        for d in deliveries:
            s = Sample(d["sample"])
            if s.leader.valid and (not self.leader.valid or s.leader.t_origin > self.leader.t_origin):
                self.leader = s.leader
            if s.sender == 0:
                t = self.leader_direct_t
                self.leader_direct_t = s.t_sent if t is None else max(t, s.t_sent)
                continue
            if s.sender >= self.n_slots or s.sender == self.id:
                continue
            old = self.neighbours[s.sender]
            if old is None or s.t_sent > old.t_sent:
                self.neighbours[s.sender] = s

    def formation_error(self, t, eta, eta_dot):
        """§5.8: the error fed to the controller, or None without a reference."""
        cfg = self.cfg
        fresh = lambda ts: t - ts < cfg["neighbor_timeout_s"]  # noqa: E731 (strict)
        full, n = self.full, self.n
        if cfg["reference"] == "Leader":  # eq. 13 with the extrapolated leader estimate
            if not self.leader.valid:
                return None
            return error_against(extrapolate_leader(self.leader, t), eta, eta_dot, self.delta_i, full)
        direct = self.leader_direct_t is not None and fresh(self.leader_direct_t)  # b_i
        if cfg["consensus"] == "DelayRobust":
            if not self.leader.valid:
                return None
            ell = extrapolate_leader(self.leader, t)
            e = error_against(ell, eta, eta_dot, self.delta_i, full)
            bound = cfg["consensus_bound_m"]
            total, w = np.zeros(n), 0.0
            for j, s in enumerate(self.neighbours):
                if s is None:
                    continue
                if not fresh(s.t_sent):
                    self.cov["stale"] += 1
                    continue
                then = extrapolate_leader(self.leader, s.t_sent)  # the OWN estimate at t_j
                delta_j = self.delta_of(j)
                term = np.zeros(n)
                for i, f in enumerate(full):
                    rho = s.eta[f] + (ell[0][f] - then[0][f])
                    if is_angle(f):
                        term[i] = wrap(eta[i] - rho)
                    else:
                        term[i] = (eta[i] - self.delta_i[f]) - (rho - delta_j[f])
                clipped = clip_position(term, full, bound)
                self.cov["clip"] += int(np.any(clipped != term))
                self.cov["nb_terms"] += 1
                total = total + clipped
                w += 1.0
            if direct or w == 0.0:
                clipped = clip_position(e[0], full, bound)
                self.cov["clip_own"] += int(np.any(clipped != e[0]))
                total = total + clipped
                w += 1.0
            return total / w, e[1], e[2]
        # consensus = reconstructed
        s_eta, s_ev, s_dd, w = np.zeros(n), np.zeros(n), np.zeros(n), 0.0
        for j, s in enumerate(self.neighbours):
            if s is None:
                continue
            if not fresh(s.t_sent):
                self.cov["stale"] += 1
                continue
            r = reconstruct(s, t)
            delta_j = self.delta_of(j)
            for i, f in enumerate(full):
                if is_angle(f):
                    s_eta[i] += wrap(eta[i] - r[0][f])
                else:
                    s_eta[i] += (eta[i] - self.delta_i[f]) - (r[0][f] - delta_j[f])
                s_ev[i] += eta_dot[i] - r[1][f]
                s_dd[i] += r[2][f]
            self.cov["nb_terms"] += 1
            w += 1.0
        if (direct or w == 0.0) and self.leader.valid:
            e = error_against(extrapolate_leader(self.leader, t), eta, eta_dot, self.delta_i, full)
            s_eta, s_ev, s_dd = s_eta + e[0], s_ev + e[1], s_dd + e[2]
            w += 1.0
        if w == 0.0:
            return None
        return s_eta / w, s_ev / w, s_dd / w

    def step(self, k, eta6, nu6, deliveries):
        """§5.4 follower_step: returns (τ (6), the sample dict or None, telemetry dict)."""
        cfg, n, full = self.cfg, self.n, self.full
        t = tick_time(k, self.dt)
        eta, nu = np.array(eta6[:n], dtype=float), np.array(nu6[:n], dtype=float)
        self.ingest(deliveries)
        j, j_inv = kinematics(self.kind, eta)
        eta_dot = j @ nu
        eta_full, eta_dot_full = scatter(eta, self.kind), scatter(eta_dot, self.kind)
        err = self.formation_error(t, eta, eta_dot)
        if err is not None and cfg["tau_max"] is not None and cfg["crab"] == "Ilos":
            err = (err[0].copy(), err[1].copy(), err[2])
            self.y_int = ilos_crab_turn(err, eta[HEADING_INDEX[self.kind]], self.y_int, HEADING_INDEX[self.kind], self.dt)
        if err is None:
            tau, s_norm, z_norm, kind, b_hat = np.zeros(n), 0.0, 0.0, 1, np.zeros(n)
            self.cov["waiting"] += 1
        else:
            tau, s, z, b_hat = self.ctrl.step(eta, nu, j, j_inv, err)
            s_norm, z_norm, kind = norm(s), norm(z), 2
        if not np.all(np.isfinite(tau)):
            raise ArithmeticError(f"non-finite τ at t = {t}")
        if self.last_sample is None:
            xi_sq = math.inf
        else:
            rec = reconstruct(self.last_sample, t)
            xi_sq = weighted_gap(eta_full, eta_dot_full, rec, cfg["trigger_weights"], full)
        triggered, sigma_used = self.trigger.step(k, xi_sq, z_norm * z_norm)
        if cfg["reference"] == "Consensus" and not triggered:  # §5.8 heartbeat
            if self.last_sample is not None and t - self.last_sample.t_sent >= cfg["heartbeat_s"]:
                triggered = True
                self.cov["heartbeat"] += 1
        sample = None
        if triggered:  # §5.12
            le = self.leader
            sample = {
                "sender": self.id,
                "hold": self.hold_code,
                "seq": self.seq,
                "t_sent": t,
                "eta": list(eta_full),
                "eta_dot": list(eta_dot_full),
                "leader": {
                    "t_origin": le.t_origin,
                    "eta": list(le.eta),
                    "eta_dot": list(le.eta_dot),
                    "eta_ddot": list(le.eta_ddot),
                    "valid": 1 if le.valid else 0,
                },
            }
            self.last_sample = Sample(sample)
            self.seq += 1
            self.cov["triggers"] += 1
        telemetry = {  # §5.13
            "kind": kind,
            "triggered": 1 if triggered else 0,
            "sample_seq": sample["seq"] if triggered else 0,
            "sigma": sigma_used,
            "xi_sq": 0.0 if math.isinf(xi_sq) else xi_sq,
            "s_norm": s_norm,
            "w_hat_norm": float(np.linalg.norm(self.ctrl.w_hat)),
            "lambda_hat": list(pad6(self.ctrl.lam)),
            "bhat": list(pad6(b_hat)),
        }
        return pad6(tau), sample, telemetry


# ---------------------------------------------------------------------------------------------
# Comparison
# ---------------------------------------------------------------------------------------------


class Disagreement(Exception):
    pass


class Comparer:
    def __init__(self, case):
        self.case = case
        # max_rel: over the values large enough for the relative test to bind (REL_TOL·|x| >=
        # the floor); usage: the largest |diff| / (REL_TOL·max + floor) over all values (< 1).
        self.max_rel, self.usage = 0.0, 0.0

    def close(self, k, field, index, rust, py, floor=ABS_FLOOR):
        rust, py = float(rust), float(py)
        diff = abs(rust - py)
        big = max(abs(rust), abs(py))
        if not diff <= REL_TOL * big + floor:  # also catches NaN
            raise Disagreement(f"case {self.case}: tick {k}, field {field}, index {index}: rust {rust!r}, python {py!r}")
        self.usage = max(self.usage, diff / (REL_TOL * big + floor))
        if REL_TOL * big >= floor:
            self.max_rel = max(self.max_rel, diff / big)

    def exact(self, k, field, rust, py):
        if rust != py:
            raise Disagreement(f"case {self.case}: tick {k}, field {field}, index -: rust {rust!r}, python {py!r}")

    def vec(self, k, field, rust, py):
        if len(rust) != len(py):
            raise Disagreement(f"case {self.case}: tick {k}, field {field}, index -: rust {len(rust)} entries, python {len(py)}")
        floor = ABS_FLOOR * max([1.0] + [abs(float(x)) for x in list(rust) + list(py)])
        for i, (a, b) in enumerate(zip(rust, py)):
            self.close(k, field, i, a, b, floor)

    def sample(self, k, rust, py):
        if (rust is None) != (py is None):
            raise Disagreement(
                f"case {self.case}: tick {k}, field sample, index -: rust {'a sample' if rust else 'none'}, "
                f"python {'a sample' if py else 'none'}"
            )
        if rust is None:
            return
        for name in ("sender", "hold", "seq"):
            self.exact(k, "sample." + name, rust[name], py[name])
        self.close(k, "sample.t_sent", "-", rust["t_sent"], py["t_sent"])
        self.vec(k, "sample.eta", rust["eta"], py["eta"])
        self.vec(k, "sample.eta_dot", rust["eta_dot"], py["eta_dot"])
        rl, pl = rust["leader"], py["leader"]
        self.exact(k, "sample.leader.valid", rl["valid"], pl["valid"])
        self.close(k, "sample.leader.t_origin", "-", rl["t_origin"], pl["t_origin"])
        for name in ("eta", "eta_dot", "eta_ddot"):
            self.vec(k, "sample.leader." + name, rl[name], pl[name])


def run_case(path):
    with open(path, encoding="utf-8") as fh:
        case = json.load(fh)
    name, cfg, ticks = case["name"], case["config"], case["ticks"]
    follower = Follower(cfg)
    cmp = Comparer(name)
    for tk in ticks:
        k = tk["k"]
        tau, sample, tel = follower.step(k, tk["eta"], tk["nu"], tk["deliveries"])
        rust = tk["rust"]
        cmp.vec(k, "tau", rust["tau"], tau)
        cmp.sample(k, rust["sample"], sample)
        rt = rust["telemetry"]
        for f in ("kind", "triggered", "sample_seq"):
            cmp.exact(k, f, rt[f], tel[f])
        for f in ("sigma", "xi_sq", "s_norm", "w_hat_norm"):
            cmp.close(k, f, "-", rt[f], tel[f])
        for f in ("lambda_hat", "bhat"):
            cmp.vec(k, f, rt[f], tel[f])
    cov = dict(follower.cov)
    cov.update(follower.ctrl.cov)
    print(f"case {name}: {len(ticks)} ticks agree, max rel diff {cmp.max_rel:.3e} (tolerance used {cmp.usage:.1e})")
    print("  coverage: " + ", ".join(f"{k} {v}" for k, v in cov.items()))
    missing = [r for r in case.get("require", []) if cov.get(r, 0) == 0]
    if missing:
        raise Disagreement(f"case {name}: the inputs do not excite {', '.join(missing)} (coverage above)")


def main(argv):
    if len(argv) < 2:
        print("usage: daftc_reference.py CASE.json [CASE.json ...]", file=sys.stderr)
        return 2
    for path in argv[1:]:
        try:
            run_case(path)
        except Disagreement as d:
            print(f"DISAGREEMENT {d}")
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
