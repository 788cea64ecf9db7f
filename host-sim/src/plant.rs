//! The SRB plant: the "truth" the closed-loop simulator integrates.
//!
//! The same three rigid bodies and rigid mounts as the NMPC's model (FORMULATION.md), but integrated as a
//! physical system rather than discretized like the NMPC: the interaction wrenches `λ` are not inputs but
//! the plant's own constraint forces, solved at every derivative evaluation so that the coupling holds;
//! classical RK4 at a substep of 1 ms or finer; and after every substep the poses and velocities are
//! projected back onto the constraint manifold, so that drift cannot accumulate over a long run. The
//! commanded GRFs reach the stance feet through an actuator model: a pure delay, a first-order lag and a
//! clip to the friction pyramid, in that order.
//!
//! The plant inherits one property of the formulation worth knowing: its coupling torque `(τx, τy, 0)`
//! lies in the world xy-plane rather than perpendicular to the common body z-axis, so once the team tilts
//! the mounts do work `Σᵢ τⁱ·(ωⁱ − ωᴸ)` on the free relative yaw and kinetic energy is not conserved
//! (about 1 % over a second of brisk tumbling; see the tests). Momentum is: the wrenches are internal.

use std::collections::VecDeque;
use std::fmt;

use tandem_core::math::dual::{jacobian, Dual};
use tandem_core::math::linalg;
use tandem_core::math::max_or_nan;
use tandem_core::math::rotation::{euler_rate_matrix, rotation};
use tandem_core::math::scalar::Scalar;
use tandem_core::math::vec3::{self, M3, V3};
use tandem_core::model::coupling::{self, Baumgarte, NPHI, NPHI_ROBOT};
use tandem_core::model::friction::FrictionParams;
use tandem_core::model::srb::SrbParams;
use tandem_core::model::team::{self, Stance, TeamParams, BODIES, LEGS, NLAMBDA, NU, NX, PAYLOAD, ROBOTS};

/// GRFs per robot and leg (FR, FL, RR, RL), world frame (N).
pub type Grfs = [[V3<f64>; LEGS]; ROBOTS];
/// World forces on the bodies' CoMs, robots then payload (N).
pub type Pushes = [V3<f64>; BODIES];

/// Interaction-wrench entries of the team, robot by robot.
const NL: usize = ROBOTS * NLAMBDA;
/// Velocity coordinates `(ṗ, ω)` per body, stacked; also the coordinates `(δp, δψ)` of a pose correction.
const NV: usize = 6 * BODIES;

// One λ entry per coupling row: the constraint solve is square.
const _: () = assert!(NL == NPHI);

/// Baumgarte gains of the plant's own constraint solve (`φ̈ + kd φ̇ + kp φ = 0`).
///
/// The projection after every substep removes the drift, so these only act on the tiny off-manifold
/// excursions of the RK4 stages and of rounding, steering the stage derivatives back towards the manifold
/// instead of parallel to it. `kd = 2√kp` makes the error dynamics critically damped (no ringing), with
/// `ωn = 20 rad/s`: well above the team's own motion (a few rad/s), yet `ωn·dt ≤ 0.02` at the largest
/// substep, far inside RK4's stability region, so the gains add no stiffness the integrator would feel.
pub const BAUMGARTE: Baumgarte = Baumgarte { kp: 400.0, kd: 40.0 };

/// Largest substep (s): "1 kHz or finer" — the plant must resolve what a 60 Hz controller cannot.
pub const MAX_DT: f64 = 1e-3;
/// Largest GRF delay (s). The delay line holds one command per substep; a longer delay is a typo (say,
/// milliseconds given as seconds), not an actuator.
pub const MAX_DELAY_S: f64 = 1.0;
/// The pose projection stops once every row of `φ` is this small (m, or unitless for the axis rows):
/// far below anything measurable, yet above the rounding of `φ` itself (~1e-16).
const PROJECTION_TOL: f64 = 1e-12;
/// Gauss–Newton steps allowed to reach [`PROJECTION_TOL`]. After a substep one step suffices; the
/// margin is for an initial state that is off by centimetres.
const PROJECTION_ITERATIONS: usize = 20;

/// Everything the plant needs to know.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantParams {
    /// The true bodies (its `ts` and `integrator` are the NMPC's and unused here).
    pub team: TeamParams,
    /// Friction pyramid the applied GRFs are clipped to.
    pub friction: FrictionParams,
    /// RK4 substep (s), in `(0, MAX_DT]`.
    pub dt: f64,
    /// Pure delay of the GRF commands (s), rounded to whole substeps.
    pub grf_delay_s: f64,
    /// Time constant of the first-order lag of the GRFs (s); 0 for none.
    pub grf_lag_s: f64,
}

impl PlantParams {
    /// Ideal actuators (no delay, no lag) at the largest substep allowed.
    pub fn new(team: TeamParams, friction: FrictionParams) -> Self {
        PlantParams {
            team,
            friction,
            dt: MAX_DT,
            grf_delay_s: 0.0,
            grf_lag_s: 0.0,
        }
    }

    fn validate(&self) -> Result<(), PlantError> {
        let bad = PlantError::InvalidParams;
        if !(self.dt > 0.0 && self.dt <= MAX_DT) {
            return Err(bad("dt must lie in (0, 1e-3] s"));
        }
        if !(self.grf_delay_s >= 0.0 && self.grf_delay_s <= MAX_DELAY_S) {
            return Err(bad("grf_delay_s must lie in [0, 1] s"));
        }
        if !(self.grf_lag_s >= 0.0 && self.grf_lag_s.is_finite()) {
            return Err(bad("grf_lag_s must be finite and non-negative"));
        }
        let f = &self.friction;
        if !(f.mu >= 0.0 && f.mu.is_finite() && f.fz_max >= 0.0 && f.fz_max.is_finite()) {
            return Err(bad("friction mu and fz_max must be finite and non-negative"));
        }
        let t = &self.team;
        let srb_ok = |s: &SrbParams| {
            s.mass > 0.0 && s.mass.is_finite() && s.inertia_body_inv.iter().all(|v| v.is_finite())
        };
        let mut mounts = t.robot_mount.iter().chain(t.payload_mounts.iter().flatten());
        if !(srb_ok(&t.robot) && srb_ok(&t.payload) && t.gravity.is_finite() && mounts.all(|v| v.is_finite()))
        {
            return Err(bad(
                "team masses, inertias, mounts and gravity must be finite (masses positive)",
            ));
        }
        Ok(())
    }
}

/// Why the plant refused to start or to advance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlantError {
    /// A parameter is out of range; the message says which.
    InvalidParams(&'static str),
    /// `advance` was asked for a duration that is not finite or rounds to no substep (s).
    InvalidDuration(f64),
    /// A GRF command, a stance foot position or a push is NaN or infinite; the message says which.
    NonFiniteInput(&'static str),
    /// The initial state is not finite, or the integration produced a non-finite state.
    NonFiniteState,
    /// The constraint system is singular (a degenerate pose, e.g. body z-axes horizontal).
    SingularConstraints,
    /// The pose projection did not reach the tolerance; `residual` is the largest `|φ|` left.
    ProjectionFailed { residual: f64 },
}

impl fmt::Display for PlantError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlantError::InvalidParams(why) => write!(f, "invalid plant parameters: {why}"),
            PlantError::InvalidDuration(d) => {
                write!(
                    f,
                    "cannot advance the plant by {d} s (not finite or shorter than half a substep)"
                )
            }
            PlantError::NonFiniteInput(what) => write!(f, "non-finite plant input: {what}"),
            PlantError::NonFiniteState => write!(f, "the plant state is not finite"),
            PlantError::SingularConstraints => write!(f, "the coupling constraints are singular"),
            PlantError::ProjectionFailed { residual } => {
                write!(
                    f,
                    "projection onto the coupling constraints failed (|phi| = {residual:.3e})"
                )
            }
        }
    }
}

impl std::error::Error for PlantError {}

/// What happened over one call of [`Plant::advance`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickReport {
    /// Mean over the substeps of the GRFs actually applied (after delay, lag and clip), world frame (N).
    pub grf_applied: Grfs,
    /// Mean over the substeps of the plant's constraint wrench per robot `(fx, fy, fz, τx, τy)`, each
    /// substep's value the RK4-weighted mean of its stages (the wrench whose impulse the step applied).
    pub lambda: [[f64; NLAMBDA]; ROBOTS],
    /// Largest mount-point mismatch over the substeps, measured after integrating and before the
    /// projection: the drift of the constraint solve over one substep (m).
    pub mount_error: f64,
}

/// The path from a GRF command to the force at a foot, before the clip: a delay line and a lag.
#[derive(Clone, Debug)]
struct Actuator {
    /// Commands issued but not yet acting, oldest first; always as long as the delay in substeps.
    line: VecDeque<Grfs>,
    /// Output of the first-order lag.
    lagged: Grfs,
}

impl Actuator {
    /// An actuator that has been receiving `cmd` forever: a closed loop that starts in equilibrium then
    /// starts with its equilibrium forces, not with a free fall while the delay line fills.
    fn primed(cmd: &Grfs, delay_steps: usize) -> Self {
        Actuator {
            line: VecDeque::from(vec![*cmd; delay_steps]),
            lagged: *cmd,
        }
    }

    /// The lag's output over the next substep if `cmd` is the current command (`α = 1 − e^(−dt/τ)`, the
    /// exact discretization for a command held over the substep), without changing the actuator, so that
    /// a substep that fails leaves it as it was.
    fn peek(&self, cmd: &Grfs, alpha: f64) -> Grfs {
        let delayed = self.line.front().unwrap_or(cmd);
        core::array::from_fn(|i| {
            core::array::from_fn(|leg| {
                V3::from_fn(|k, _| {
                    let y = self.lagged[i][leg][k];
                    y + alpha * (delayed[i][leg][k] - y)
                })
            })
        })
    }

    /// Moves the actuator on by one substep: `cmd` enters the delay line, `lagged` (from [`Self::peek`])
    /// becomes the lag's state.
    fn commit(&mut self, cmd: &Grfs, lagged: Grfs) {
        if self.line.pop_front().is_some() {
            self.line.push_back(*cmd);
        }
        self.lagged = lagged;
    }
}

/// Clips a GRF to the friction pyramid: the normal force to `[0, fz_max]` (a foot cannot pull, a motor
/// saturates), then each tangential component to `±μ fz` (beyond it the foot slips and friction saturates).
/// Inputs are finite ([`Plant::advance`] refuses others), so the clamps cannot panic: `μ fz ≥ 0`.
fn clip(f: V3<f64>, friction: &FrictionParams) -> V3<f64> {
    let fz = f[2].clamp(0.0, friction.fz_max);
    let m = friction.mu * fz;
    V3::new(f[0].clamp(-m, m), f[1].clamp(-m, m), fz)
}

/// The team's bodies' accelerations `(p̈, ω̇)` under the applied GRFs, the interaction wrenches `lambda`
/// (robot by robot) and the pushes (a force at a CoM adds `F/m` to its `p̈` and no torque).
fn accelerations<S: Scalar>(
    team: &TeamParams,
    stance: &Stance,
    x: &[S; NX],
    grf: &Grfs,
    lambda: &[S; NL],
    push: &Pushes,
) -> [(V3<S>, V3<S>); BODIES] {
    let mut u = [S::zero(); NU];
    for i in 0..ROBOTS {
        for leg in 0..LEGS {
            let o = team::grf_offset(i, leg);
            u[o..o + 3].copy_from_slice(vec3::lift(grf[i][leg]).as_slice());
        }
        let o = team::lambda_offset(i);
        u[o..o + NLAMBDA].copy_from_slice(&lambda[NLAMBDA * i..NLAMBDA * (i + 1)]);
    }
    let mut acc = team::accelerations(team, stance, x, &u);
    for (b, (a, _)) in acc.iter_mut().enumerate() {
        let mass = body(team, b).mass;
        *a = vec3::add(*a, vec3::lift(push[b].map(|f| f / mass)));
    }
    acc
}

fn body(team: &TeamParams, b: usize) -> &SrbParams {
    if b == PAYLOAD {
        &team.payload
    } else {
        &team.robot
    }
}

/// `ẋ` at `x` with the plant's constraint wrenches, and those wrenches.
///
/// The coupling rows `φ̈ + kd φ̇ + kp φ` are affine in `λ` (the accelerations are linear in the wrenches,
/// `φ̈` linear in the accelerations), so one exact Jacobian from dual numbers and one linear solve give the
/// `λ` that zeroes them — no iteration, no finite differences.
fn derivative(
    team: &TeamParams,
    stance: &Stance,
    grf: &Grfs,
    push: &Pushes,
    x: &[f64; NX],
) -> Result<([f64; NX], [f64; NL]), PlantError> {
    let rows = |lambda: &[Dual<NL>; NL]| {
        let xs = x.map(Dual::c);
        let acc = accelerations(team, stance, &xs, grf, lambda, push);
        coupling::residual_from(team, &BAUMGARTE, &xs, &acc)
    };
    let mut jac = [[0.0; NL]; NL];
    let rows_at_zero = jacobian(rows, &[0.0; NL], &mut jac);
    let mut piv = [0; NL];
    if !linalg::lu(NL, &mut jac, &mut piv) {
        return Err(PlantError::SingularConstraints);
    }
    let mut lambda = rows_at_zero.map(|r| -r);
    linalg::lu_solve(NL, &jac, &piv, &mut lambda);
    let acc = accelerations(team, stance, x, grf, &lambda, push);
    Ok((team::derivative_from(x, &acc), lambda))
}

/// The pushes at time `t`, refused if not finite.
fn push_at(push: &dyn Fn(f64) -> Pushes, t: f64) -> Result<Pushes, PlantError> {
    let f = push(t);
    if f.iter().flatten().all(|v| v.is_finite()) {
        Ok(f)
    } else {
        Err(PlantError::NonFiniteInput("push"))
    }
}

/// The result of one substep.
struct Substep {
    /// The state after integrating and projecting.
    x: [f64; NX],
    /// RK4-weighted mean of the stages' constraint wrenches.
    lambda: [f64; NL],
    /// Largest mount-point mismatch before the projection (m).
    mount_error: f64,
}

/// One RK4 substep from `(t, x)` with the GRFs `grf` held, then the projection.
fn substep(
    params: &PlantParams,
    t: f64,
    x: &[f64; NX],
    stance: &Stance,
    grf: &Grfs,
    push: &dyn Fn(f64) -> Pushes,
) -> Result<Substep, PlantError> {
    let (team, h) = (&params.team, params.dt);
    let stage = |ts: f64, xs: &[f64; NX]| derivative(team, stance, grf, &push_at(push, ts)?, xs);
    let at = |k: &[f64; NX], c: f64| -> [f64; NX] { core::array::from_fn(|i| x[i] + c * h * k[i]) };
    let (k1, l1) = stage(t, x)?;
    let (k2, l2) = stage(t + 0.5 * h, &at(&k1, 0.5))?;
    let (k3, l3) = stage(t + 0.5 * h, &at(&k2, 0.5))?;
    let (k4, l4) = stage(t + h, &at(&k3, 1.0))?;
    let rk4 =
        |a: &[f64], b: &[f64], c: &[f64], d: &[f64], i: usize| (a[i] + 2.0 * (b[i] + c[i]) + d[i]) / 6.0;
    let xn: [f64; NX] = core::array::from_fn(|i| x[i] + h * rk4(&k1, &k2, &k3, &k4, i));
    if !xn.iter().all(|v| v.is_finite()) {
        return Err(PlantError::NonFiniteState);
    }
    Ok(Substep {
        x: project(team, &xn)?,
        lambda: core::array::from_fn(|i| rk4(&l1, &l2, &l3, &l4, i)),
        mount_error: mount_error(team, &xn),
    })
}

/// Largest `‖(pⁱ + R(θⁱ) m_R) − (pᴸ + R(θᴸ) m_Lⁱ)‖` over the robots: the first three rows of `φⁱ`.
fn mount_error(team: &TeamParams, x: &[f64; NX]) -> f64 {
    let phi = coupling::phi(team, x);
    (0..ROBOTS)
        .map(|i| vec3::dot(mount_rows(&phi, i), mount_rows(&phi, i)).sqrt())
        .fold(0.0, max_or_nan)
}

fn mount_rows(phi: &[f64; NPHI], i: usize) -> V3<f64> {
    let o = NPHI_ROBOT * i;
    V3::new(phi[o], phi[o + 1], phi[o + 2])
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| max_or_nan(m, x.abs()))
}

/// Offset in the state of velocity coordinate `j` (`(ṗ, ω)` of body `j / 6`).
fn velocity_index(j: usize) -> usize {
    team::state_offset(j / 6) + 6 + j % 6
}

/// `φ̇(x)` and its matrix `G` in the 18 velocity coordinates: `φ̇ = G v` (it is linear in them, so the
/// dual-number Jacobian is exact).
///
/// `G` is also `∂φ/∂(δp, δψ)` for a pose correction given as a CoM shift `δp` and a small world-frame
/// rotation `δψ` per body (`δθ = A(θ) δψ`), since `φ̇ = ∂φ/∂p ṗ + ∂φ/∂θ A(θ) ω`: one map serves both
/// projections, each in the coordinates where the kinetic-energy metric is block diagonal.
fn constraint_map(team: &TeamParams, x: &[f64; NX]) -> ([f64; NPHI], [[f64; NV]; NPHI]) {
    let phi_dot = |v: &[Dual<NV>; NV]| {
        let mut xs = x.map(Dual::c);
        for (j, vj) in v.iter().enumerate() {
            xs[velocity_index(j)] = *vj;
        }
        coupling::phi_dot(team, &xs)
    };
    let v0: [f64; NV] = core::array::from_fn(|j| x[velocity_index(j)]);
    let mut g = [[0.0; NV]; NPHI];
    let values = jacobian(phi_dot, &v0, &mut g);
    (values, g)
}

/// Inverse of the kinetic-energy metric, per body: `1/m` and `I_w⁻¹ = R I_B⁻¹ Rᵀ`.
fn inverse_metric(team: &TeamParams, x: &[f64; NX]) -> [(f64, M3<f64>); BODIES] {
    core::array::from_fn(|b| {
        let o = team::state_offset(b);
        let r = rotation(V3::new(x[o + 3], x[o + 4], x[o + 5]));
        let srb = body(team, b);
        let ib_inv_rt = vec3::mat_mul(&srb.inertia_body_inv, &r.transpose());
        (1.0 / srb.mass, vec3::mat_mul(&r, &ib_inv_rt))
    })
}

/// `M⁻¹ v` in the 18 velocity coordinates.
fn apply_inverse_metric(minv: &[(f64, M3<f64>); BODIES], v: &[f64; NV]) -> [f64; NV] {
    let mut out = [0.0; NV];
    for (b, (inv_mass, inv_inertia)) in minv.iter().enumerate() {
        let o = 6 * b;
        let w = vec3::mul(inv_inertia, V3::new(v[o + 3], v[o + 4], v[o + 5]));
        for k in 0..3 {
            out[o + k] = inv_mass * v[o + k];
            out[o + 3 + k] = w[k];
        }
    }
    out
}

/// The correction `δ = −M⁻¹Gᵀ (G M⁻¹ Gᵀ)⁻¹ r` of least kinetic-energy norm with `G δ = −r`.
///
/// Weighted by mass and inertia, it is an internal impulse `Gᵀμ`: it moves no total linear momentum (nor
/// the team's CoM, for a pose step) and, for velocities, it only ever removes kinetic energy.
fn min_norm_correction(
    g: &[[f64; NV]; NPHI],
    minv: &[(f64, M3<f64>); BODIES],
    r: &[f64; NPHI],
) -> Result<[f64; NV], PlantError> {
    let h: [[f64; NV]; NPHI] = core::array::from_fn(|o| apply_inverse_metric(minv, &g[o]));
    let mut s: [[f64; NPHI]; NPHI] =
        core::array::from_fn(|a| core::array::from_fn(|c| (0..NV).map(|j| g[a][j] * h[c][j]).sum()));
    if !linalg::cholesky(NPHI, &mut s) {
        return Err(PlantError::SingularConstraints);
    }
    let mut mu = *r;
    linalg::cholesky_solve(NPHI, &s, &mut mu);
    Ok(core::array::from_fn(|j| {
        -(0..NPHI).map(|o| mu[o] * h[o][j]).sum::<f64>()
    }))
}

/// Projects `x` onto the constraint manifold: the poses onto `φ = 0` by Gauss–Newton steps of the
/// minimum-norm correction, then the velocities onto `φ̇ = 0` (one step: `φ̇` is linear in them).
fn project(team: &TeamParams, x: &[f64; NX]) -> Result<[f64; NX], PlantError> {
    let mut x = *x;
    let mut phi = coupling::phi(team, &x);
    let mut iterations = 0;
    while max_abs(&phi) > PROJECTION_TOL {
        if iterations == PROJECTION_ITERATIONS || !phi.iter().all(|v| v.is_finite()) {
            return Err(PlantError::ProjectionFailed {
                residual: max_abs(&phi),
            });
        }
        let (_, g) = constraint_map(team, &x);
        let d = min_norm_correction(&g, &inverse_metric(team, &x), &phi)?;
        for b in 0..BODIES {
            let o = team::state_offset(b);
            let dtheta = vec3::mul(
                &euler_rate_matrix(V3::new(x[o + 3], x[o + 4], x[o + 5])),
                V3::new(d[6 * b + 3], d[6 * b + 4], d[6 * b + 5]),
            );
            for k in 0..3 {
                x[o + k] += d[6 * b + k];
                x[o + 3 + k] += dtheta[k];
            }
        }
        phi = coupling::phi(team, &x);
        iterations += 1;
    }
    let (phi_dot, g) = constraint_map(team, &x);
    let d = min_norm_correction(&g, &inverse_metric(team, &x), &phi_dot)?;
    for (j, dj) in d.iter().enumerate() {
        x[velocity_index(j)] += dj;
    }
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(PlantError::NonFiniteState)
    }
}

/// The simulated team.
#[derive(Clone, Debug)]
pub struct Plant {
    params: PlantParams,
    x: [f64; NX],
    /// Substeps taken; the time is `steps · dt`, free of the rounding a running sum would collect.
    steps: u64,
    /// The sum of the durations the caller has advanced by: `steps` follows it to the nearest substep.
    clock: f64,
    /// The GRF delay in substeps.
    delay_steps: usize,
    /// The lag's `α = 1 − e^(−dt/τ)` (1 without lag: `e^(−∞) = 0`).
    alpha: f64,
    /// `None` until the first command, which primes it (see [`Actuator::primed`]).
    actuator: Option<Actuator>,
}

impl Plant {
    /// A plant at time 0 in state `x0`, projected onto the constraint manifold (positions, then velocities:
    /// the minimum kinetic-energy-norm correction, which keeps the total linear momentum and the CoM).
    pub fn new(params: PlantParams, x0: [f64; NX]) -> Result<Plant, PlantError> {
        params.validate()?;
        if !x0.iter().all(|v| v.is_finite()) {
            return Err(PlantError::NonFiniteState);
        }
        Ok(Plant {
            x: project(&params.team, &x0)?,
            steps: 0,
            clock: 0.0,
            delay_steps: (params.grf_delay_s / params.dt).round() as usize,
            alpha: 1.0 - (-params.dt / params.grf_lag_s).exp(),
            actuator: None,
            params,
        })
    }

    /// The parameters the plant runs with (the closed loop needs `dt`, the true bodies, ...).
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// The current state (36: per body `p`, `θ`, `ṗ`, `ω`).
    pub fn state(&self) -> &[f64; NX] {
        &self.x
    }

    /// The current time (s): a whole number of substeps, within half a substep of the sum of the
    /// durations advanced by.
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.params.dt
    }

    /// Advances by `duration` (to the substep nearest to the sum of all durations so far) with the
    /// commanded GRFs `grf_cmd` held and the feet of `stance` (stance feet take the clipped force, swing
    /// feet none); `push(t)` gives the world forces on the three CoMs at any time `t` (it is called at
    /// every RK4 stage).
    ///
    /// Non-finite commands, stance feet or pushes are refused with [`PlantError::NonFiniteInput`] rather
    /// than clipped to something: a NaN from the controller is a bug to report, not a force. Every error
    /// leaves the plant at the last substep that succeeded (state, time and actuators agree).
    pub fn advance(
        &mut self,
        duration: f64,
        stance: &Stance,
        grf_cmd: &Grfs,
        push: &dyn Fn(f64) -> Pushes,
    ) -> Result<TickReport, PlantError> {
        // The caller's clock, not each duration, is rounded to the substep grid: 60 Hz ticks of 16.67
        // substeps then take 17, 17, 16, ... and the plant never drifts away from the caller's time.
        let target = self.clock + duration;
        let substeps = (target / self.params.dt).round() - self.steps as f64;
        if !(duration >= 0.0 && substeps >= 1.0 && substeps.is_finite()) {
            return Err(PlantError::InvalidDuration(duration));
        }
        if !grf_cmd.iter().flatten().flatten().all(|v| v.is_finite()) {
            return Err(PlantError::NonFiniteInput("GRF command"));
        }
        let bad_foot = |i: usize, leg: usize| {
            stance.contact[i][leg] && !stance.feet[i][leg].iter().all(|v| v.is_finite())
        };
        if (0..ROBOTS).any(|i| (0..LEGS).any(|leg| bad_foot(i, leg))) {
            return Err(PlantError::NonFiniteInput("stance foot position"));
        }
        let delay_steps = self.delay_steps;
        let actuator = self
            .actuator
            .get_or_insert_with(|| Actuator::primed(grf_cmd, delay_steps));
        let mut grf_sum = [[V3::zeros(); LEGS]; ROBOTS];
        let mut lambda_sum = [0.0; NL];
        let mut mount_error = 0.0_f64;
        let substeps = substeps as u64;
        for _ in 0..substeps {
            let lagged = actuator.peek(grf_cmd, self.alpha);
            let applied: Grfs = core::array::from_fn(|i| {
                core::array::from_fn(|leg| {
                    if stance.contact[i][leg] {
                        clip(lagged[i][leg], &self.params.friction)
                    } else {
                        V3::zeros()
                    }
                })
            });
            let t = self.steps as f64 * self.params.dt;
            let step = substep(&self.params, t, &self.x, stance, &applied, push)?;
            actuator.commit(grf_cmd, lagged);
            self.x = step.x;
            self.steps += 1;
            for (sum, f) in grf_sum.iter_mut().flatten().zip(applied.iter().flatten()) {
                *sum = vec3::add(*sum, *f);
            }
            for (sum, l) in lambda_sum.iter_mut().zip(step.lambda) {
                *sum += l;
            }
            mount_error = max_or_nan(mount_error, step.mount_error);
        }
        self.clock = target;
        let n = substeps as f64;
        Ok(TickReport {
            grf_applied: grf_sum.map(|robot| robot.map(|f| f.map(|v| v / n))),
            lambda: core::array::from_fn(|i| core::array::from_fn(|k| lambda_sum[NLAMBDA * i + k] / n)),
            mount_error,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_core::model::team::Integrator;

    const FRICTION: FrictionParams = FrictionParams {
        mu: 0.6,
        fz_max: 150.0,
    };
    const TICK: f64 = 1.0 / 60.0;
    const ROBOT_MASS: f64 = 15.2;
    const PAYLOAD_MASS: f64 = 5.0;

    fn team(gravity: f64) -> TeamParams {
        TeamParams {
            robot: SrbParams::diagonal(ROBOT_MASS, [0.17, 0.48, 0.54]).unwrap(),
            robot_mount: V3::new(0.0, 0.0, 0.1),
            payload: SrbParams::diagonal(PAYLOAD_MASS, [0.0542, 0.2833, 0.3042]).unwrap(),
            payload_mounts: [V3::new(0.5, 0.0, 0.0), V3::new(-0.5, 0.0, 0.0)],
            gravity,
            ts: TICK,
            integrator: Integrator::Euler,
        }
    }

    /// Robots at (±0.5, 0, 0.28), payload at (0, 0, 0.38), level and at rest: the mounts coincide.
    fn nominal() -> [f64; NX] {
        let mut x = [0.0; NX];
        x[0..3].copy_from_slice(&[0.5, 0.0, 0.28]);
        x[12..15].copy_from_slice(&[-0.5, 0.0, 0.28]);
        x[24..27].copy_from_slice(&[0.0, 0.0, 0.38]);
        x
    }

    /// Go2-like feet on the ground around each robot of `x`, FR, FL, RR, RL.
    fn stance(contact: [[bool; LEGS]; ROBOTS]) -> Stance {
        let x = nominal();
        let offsets = [[0.19, -0.14], [0.19, 0.14], [-0.19, -0.14], [-0.19, 0.14]];
        Stance {
            contact,
            feet: core::array::from_fn(|i| {
                let o = team::state_offset(i);
                offsets.map(|[dx, dy]| V3::new(x[o] + dx, x[o + 1] + dy, 0.0))
            }),
        }
    }

    fn floating() -> Stance {
        stance([[false; LEGS]; ROBOTS])
    }

    fn no_push(_: f64) -> Pushes {
        [V3::zeros(); BODIES]
    }

    fn part(x: &[f64; NX], b: usize, k: usize) -> V3<f64> {
        let o = team::state_offset(b) + k;
        V3::new(x[o], x[o + 1], x[o + 2])
    }

    /// Total linear momentum and total angular momentum about the origin.
    fn momentum(team: &TeamParams, x: &[f64; NX]) -> (V3<f64>, V3<f64>) {
        let (mut lin, mut ang) = (V3::zeros(), V3::zeros());
        for b in 0..BODIES {
            let srb = body(team, b);
            let (p, v, w) = (part(x, b, 0), part(x, b, 6), part(x, b, 9));
            let r = rotation(part(x, b, 3));
            let spin = vec3::mul(&r, vec3::mul(&srb.inertia_body, vec3::mul_t(&r, w)));
            let mv = vec3::scale(v, srb.mass);
            lin = vec3::add(lin, mv);
            ang = vec3::add(ang, vec3::add(vec3::cross(p, mv), spin));
        }
        (lin, ang)
    }

    fn kinetic_energy(team: &TeamParams, x: &[f64; NX]) -> f64 {
        (0..BODIES)
            .map(|b| {
                let srb = body(team, b);
                let (v, w) = (part(x, b, 6), part(x, b, 9));
                let wb = vec3::mul_t(&rotation(part(x, b, 3)), w);
                0.5 * srb.mass * vec3::dot(v, v) + 0.5 * vec3::dot(wb, vec3::mul(&srb.inertia_body, wb))
            })
            .sum()
    }

    fn norm(v: V3<f64>) -> f64 {
        vec3::dot(v, v).sqrt()
    }

    /// Runs `ticks` ticks at 60 Hz and returns the largest mount error seen.
    fn run(plant: &mut Plant, ticks: usize, stance: &Stance, grf: &Grfs) -> f64 {
        (0..ticks)
            .map(|_| plant.advance(TICK, stance, grf, &no_push).unwrap().mount_error)
            .fold(0.0, max_or_nan)
    }

    /// Angular velocity of robot `i` relative to the payload.
    fn relative_omega(x: &[f64; NX], i: usize) -> V3<f64> {
        vec3::sub(part(x, i, 9), part(x, PAYLOAD, 9))
    }

    /// A free team (no feet, no gravity), tilted, yawed and tumbling with arbitrary velocities (made
    /// consistent by `new`), for 1 s in 1000 substeps.
    ///
    /// The interaction wrenches are internal: equal and opposite forces at coinciding mount points and
    /// opposite torques, so linear momentum is conserved to rounding (RK4 conserves linear invariants
    /// exactly, and the projections are internal impulses) and angular momentum about the origin up to
    /// RK4's truncation error. Kinetic energy is NOT conserved by this model: the formulation's coupling
    /// torque `(τx, τy, 0)` lies in the world xy-plane, not perpendicular to the common body z-axis, so
    /// once the team tilts it does work `Σᵢ τⁱ·(ωⁱ − ωᴸ)` on the free relative yaw. (That work is
    /// independent of `dt` — 1.06 % of the energy here with 1 ms and with 0.25 ms substeps — so it is the
    /// model, not the integrator.) The test checks the energy balance against that work instead.
    #[test]
    fn free_team_conserves_momentum_and_balances_energy() {
        let team = team(0.0);
        let mut x0 = nominal();
        let v = [
            [0.3, -0.2, 0.1, 0.4, -0.3, 0.8],
            [-0.1, 0.25, -0.2, -0.2, 0.5, -0.6],
            [0.05, 0.1, 0.3, 0.3, 0.2, 0.4],
        ];
        for b in 0..BODIES {
            let o = team::state_offset(b);
            x0[o + 3..o + 6].copy_from_slice(&[0.1, -0.05, 0.3]);
            x0[o + 6..o + 12].copy_from_slice(&v[b]);
        }
        let params = PlantParams::new(team, FRICTION);
        let mut plant = Plant::new(params, x0).unwrap();
        let start = *plant.state();
        let (lin0, ang0) = momentum(&team, &start);
        let ke0 = kinetic_energy(&team, &start);
        let (mut work, mut worst) = (0.0, 0.0_f64);
        for _ in 0..1000 {
            let before = *plant.state();
            let r = plant
                .advance(params.dt, &floating(), &[[V3::zeros(); LEGS]; ROBOTS], &no_push)
                .unwrap();
            for i in 0..ROBOTS {
                let tau = V3::new(r.lambda[i][3], r.lambda[i][4], 0.0);
                let w = vec3::add(relative_omega(&before, i), relative_omega(plant.state(), i));
                work += 0.5 * params.dt * vec3::dot(tau, w);
            }
            worst = max_or_nan(worst, r.mount_error);
        }
        let end = plant.state();
        let (lin, ang) = momentum(&team, end);
        let dke = kinetic_energy(&team, end) - ke0;
        let dlin = norm(vec3::sub(lin, lin0)) / norm(lin0);
        let dang = norm(vec3::sub(ang, ang0)) / norm(ang0);
        let imbalance = (dke - work).abs() / ke0;
        eprintln!(
            "free: |dP|/|P| {dlin:.3e}, |dL|/|L| {dang:.3e}, dKE/KE {:.3e}, work/KE {:.3e}, \
             imbalance/KE {imbalance:.3e}, mount error {worst:.3e}",
            dke / ke0,
            work / ke0
        );
        assert!((plant.time() - 1.0).abs() < 1e-12);
        // The team really moved and tilted: this is not a test of a team at rest.
        assert!(norm(vec3::sub(part(end, PAYLOAD, 0), part(&start, PAYLOAD, 0))) > 0.05);
        assert!(end[PAYLOAD * 12 + 4].abs() > 0.2);
        assert!(dlin < 1e-12, "linear momentum drifted by {dlin:e}");
        assert!(dang < 1e-9, "angular momentum drifted by {dang:e}");
        assert!(imbalance < 1e-5, "energy change {dke:e} J vs work {work:e} J");
        assert!(worst < 1e-9, "mount error {worst:e}");
    }

    /// Robot 1 spins about its vertical axis 0.5 rad/s faster than the payload, which turns with robot 2 at
    /// 0.3 rad/s about the team's vertical axis. The mounts leave relative yaw free, so after 1 s robot 1
    /// has turned 0.5 rad against the payload, the whole assembly 0.3 rad, the z-axes stay vertical and
    /// aligned, and (z vertical: the coupling is workless) the kinetic energy is conserved.
    #[test]
    fn relative_yaw_is_free_and_roll_pitch_locked() {
        let team = team(0.0);
        let mut x0 = nominal();
        let (w_team, w_rel) = (0.3, 0.5);
        // Velocities of rigid rotation about the payload's CoM (the team's CoM) plus robot 1's spin.
        x0[6..9].copy_from_slice(&[0.0, 0.5 * w_team, 0.0]);
        x0[11] = w_team + w_rel;
        x0[18..21].copy_from_slice(&[0.0, -0.5 * w_team, 0.0]);
        x0[23] = w_team;
        x0[35] = w_team;
        let mut plant = Plant::new(PlantParams::new(team, FRICTION), x0).unwrap();
        let moved = max_abs(&core::array::from_fn::<f64, NX, _>(|k| plant.state()[k] - x0[k]));
        assert!(
            moved < 1e-12,
            "the initial state was consistent, yet the projection moved it by {moved:e}"
        );
        let ke0 = kinetic_energy(&team, &x0);
        let worst = run(&mut plant, 60, &floating(), &[[V3::zeros(); LEGS]; ROBOTS]);
        let x = plant.state();
        let yaw = |b: usize| x[team::state_offset(b) + 5];
        let phi = coupling::phi(&team, x);
        let axes = (0..ROBOTS)
            .map(|i| max_abs(&phi[NPHI_ROBOT * i + 3..NPHI_ROBOT * (i + 1)]))
            .fold(0.0, max_or_nan);
        let tilt = (0..BODIES)
            .map(|b| max_abs(&part(x, b, 3).as_slice()[..2]))
            .fold(0.0, max_or_nan);
        let dke = (kinetic_energy(&team, x) - ke0).abs() / ke0;
        eprintln!(
            "yaw: relative {:.12}, team {:.12}, tilt {tilt:.3e}, axes {axes:.3e}, dKE/KE {dke:.3e}, \
             mount {worst:.3e}",
            yaw(0) - yaw(PAYLOAD),
            yaw(PAYLOAD)
        );
        assert!((plant.time() - 1.0).abs() < 1e-12);
        assert!((yaw(0) - yaw(PAYLOAD) - w_rel).abs() < 1e-9);
        assert!((yaw(PAYLOAD) - w_team).abs() < 1e-9 && (yaw(1) - w_team).abs() < 1e-9);
        let (c, s) = (w_team.cos(), w_team.sin());
        for (b, want) in [
            V3::new(0.5 * c, 0.5 * s, 0.28),
            V3::new(-0.5 * c, -0.5 * s, 0.28),
            V3::new(0.0, 0.0, 0.38),
        ]
        .iter()
        .enumerate()
        {
            assert!(
                norm(vec3::sub(part(x, b, 0), *want)) < 1e-9,
                "body {b} at {:?}",
                part(x, b, 0)
            );
        }
        assert!(tilt < 1e-12 && axes < 1e-12);
        assert!(dke < 1e-9, "kinetic energy changed by {dke:e}");
        assert!(worst < 1e-9, "mount error {worst:e}");
    }

    /// All eight feet down, each commanded an eighth of the team's weight: the team is in equilibrium
    /// (the feet are symmetric about each robot's CoM, the payload hangs half on each mount), so it stays
    /// put, the feet carry the weight and each mount carries half the payload.
    #[test]
    fn standing_team_stays_put() {
        let team = team(9.81);
        let weight = (2.0 * ROBOT_MASS + PAYLOAD_MASS) * team.gravity;
        let grf = [[V3::new(0.0, 0.0, weight / 8.0); LEGS]; ROBOTS];
        let mut plant = Plant::new(PlantParams::new(team, FRICTION), nominal()).unwrap();
        let (mut vertical, mut lambda_err, mut worst) = (0.0_f64, 0.0_f64, 0.0_f64);
        let want_lambda = [0.0, 0.0, -0.5 * PAYLOAD_MASS * team.gravity, 0.0, 0.0];
        for _ in 0..60 {
            let r = plant
                .advance(TICK, &stance([[true; LEGS]; ROBOTS]), &grf, &no_push)
                .unwrap();
            let fz: f64 = r.grf_applied.iter().flatten().map(|f| f[2]).sum();
            vertical = max_or_nan(vertical, (fz - weight).abs());
            for l in r.lambda {
                lambda_err = max_or_nan(
                    lambda_err,
                    max_abs(&core::array::from_fn::<f64, NLAMBDA, _>(|k| {
                        l[k] - want_lambda[k]
                    })),
                );
            }
            worst = max_or_nan(worst, r.mount_error);
        }
        let x = plant.state();
        let drift = max_abs(&core::array::from_fn::<f64, NX, _>(|k| x[k] - nominal()[k]));
        eprintln!(
            "standing: drift {drift:.3e}, |sum fz - W| {vertical:.3e} N, lambda error {lambda_err:.3e}, \
             mount {worst:.3e}"
        );
        assert!(drift < 1e-9, "the team moved by {drift:e}");
        assert!(vertical < 1e-9 * weight);
        assert!(lambda_err < 1e-9, "mount wrench off by {lambda_err:e}");
        assert!(worst < 1e-12);
    }

    /// Commands outside the pyramid are clipped onto it, swing feet get nothing, and what the report says
    /// was applied is what moved the team (momentum change = applied force × time, without gravity).
    #[test]
    fn commands_are_clipped_and_swing_feet_ignored() {
        let team = team(0.0);
        let contact = [[true, true, false, false], [true, false, false, false]];
        let mut grf = [[V3::new(1.0, 1.0, 20.0); LEGS]; ROBOTS];
        grf[0][0] = V3::new(100.0, -50.0, 60.0); // tangential beyond μ fz = 36
        grf[0][1] = V3::new(0.0, 10.0, 400.0); // normal beyond fz_max
        grf[0][2] = V3::new(5.0, 5.0, 50.0); // swing
        grf[1][0] = V3::new(10.0, 0.0, -20.0); // pulling
        let mut want = [[V3::zeros(); LEGS]; ROBOTS];
        want[0][0] = V3::new(36.0, -36.0, 60.0);
        want[0][1] = V3::new(0.0, 10.0, 150.0);
        let mut plant = Plant::new(PlantParams::new(team, FRICTION), nominal()).unwrap();
        let lin0 = momentum(&team, plant.state()).0;
        for _ in 0..6 {
            let r = plant.advance(TICK, &stance(contact), &grf, &no_push).unwrap();
            for (got, want) in r.grf_applied.iter().flatten().zip(want.iter().flatten()) {
                assert!(
                    norm(vec3::sub(*got, *want)) < 1e-12,
                    "applied {got:?}, want {want:?}"
                );
            }
        }
        let total = want.iter().flatten().fold(V3::zeros(), |s, f| vec3::add(s, *f));
        let dlin = vec3::sub(momentum(&team, plant.state()).0, lin0);
        let err = norm(vec3::sub(dlin, vec3::scale(total, plant.time())));
        eprintln!("clip: momentum change {dlin:?}, error {err:.3e}");
        assert!(err < 1e-9 * norm(dlin));
    }

    /// A step in the command reaches the foot after the delay (10.4 ms → 10 substeps) and then rises as
    /// `1 − e^(−t/τ)`; the clip acts on the lagged force (fx/fz = 0.8 > μ: fx is held at μ fz throughout).
    /// A plant whose first command is the step applies it at once: the actuator starts primed.
    #[test]
    fn delay_and_lag_shape_a_step() {
        let team = team(0.0);
        let params = PlantParams {
            dt: 1e-3,
            grf_delay_s: 0.0104,
            grf_lag_s: 0.02,
            ..PlantParams::new(team, FRICTION)
        };
        let stance = stance([[true, false, false, false], [false; LEGS]]);
        let mut step = [[V3::zeros(); LEGS]; ROBOTS];
        step[0][0] = V3::new(40.0, 0.0, 50.0);
        let mut plant = Plant::new(params, nominal()).unwrap();
        plant
            .advance(0.005, &stance, &[[V3::zeros(); LEGS]; ROBOTS], &no_push)
            .unwrap();
        let mut worst = 0.0_f64;
        for j in 0..80 {
            let got = plant
                .advance(params.dt, &stance, &step, &no_push)
                .unwrap()
                .grf_applied[0][0];
            // Over substep j the lag has seen the step for j − 9 substeps (its value at the substep's end).
            let rise = if j < 10 {
                0.0
            } else {
                1.0 - (-((j - 9) as f64) * params.dt / params.grf_lag_s).exp()
            };
            let want = V3::new(0.6 * 50.0 * rise, 0.0, 50.0 * rise);
            worst = max_or_nan(worst, norm(vec3::sub(got, want)));
        }
        eprintln!("delay/lag: worst deviation {worst:.3e} N");
        assert!(worst < 1e-9);
        let mut primed = Plant::new(params, nominal()).unwrap();
        let first = primed
            .advance(params.dt, &stance, &step, &no_push)
            .unwrap()
            .grf_applied[0][0];
        assert_eq!(first, V3::new(30.0, 0.0, 50.0));
    }

    /// Pushes change the total linear momentum by their impulse, evaluated at the RK4 stage times: a
    /// ramp on the payload (impulse F₁T/2, which a push sampled once per substep would miss by F₁dt/2)
    /// plus constant pushes; after the push the momentum stays.
    #[test]
    fn push_impulse_changes_momentum() {
        let team = team(0.0);
        let mut plant = Plant::new(PlantParams::new(team, FRICTION), nominal()).unwrap();
        let lin0 = momentum(&team, plant.state()).0;
        let (t0, duration) = (plant.time(), 0.3);
        let (f0, f1, g) = (
            V3::new(3.0, -2.0, 5.0),
            V3::new(-4.0, 4.0, 2.0),
            V3::new(0.0, 1.5, -1.0),
        );
        let push = |t: f64| -> Pushes {
            let ramp = (t - t0) / duration;
            [V3::zeros(), g, vec3::add(f0, vec3::scale(f1, ramp))]
        };
        let none = [[V3::zeros(); LEGS]; ROBOTS];
        for _ in 0..18 {
            plant.advance(TICK, &floating(), &none, &push).unwrap();
        }
        assert!((plant.time() - duration).abs() < 1e-12);
        let want = vec3::scale(vec3::add(vec3::add(f0, vec3::scale(f1, 0.5)), g), duration);
        let dlin = vec3::sub(momentum(&team, plant.state()).0, lin0);
        let err = norm(vec3::sub(dlin, want));
        run(&mut plant, 6, &floating(), &none);
        let after = norm(vec3::sub(vec3::sub(momentum(&team, plant.state()).0, lin0), dlin));
        eprintln!("push: momentum change {dlin:?}, want {want:?}, error {err:.3e}, after {after:.3e}");
        assert!(err < 1e-12 * norm(want));
        assert!(after < 1e-12 * norm(want));
    }

    /// `new` projects a state that is off the manifold (a robot 1 cm and 0.05 rad off, velocities
    /// arbitrary) onto `φ = 0`, `φ̇ = 0` with internal corrections: the team's CoM and linear momentum stay.
    #[test]
    fn initial_state_is_projected_onto_the_constraints() {
        let team = team(9.81);
        let mut x0 = nominal();
        x0[0] += 0.01;
        x0[3] = 0.05;
        x0[20] = -0.3;
        x0[30..33].copy_from_slice(&[0.2, 0.1, -0.4]);
        let plant = Plant::new(PlantParams::new(team, FRICTION), x0).unwrap();
        let x = plant.state();
        let com = |x: &[f64; NX]| {
            (0..BODIES).fold(V3::zeros(), |s, b| {
                vec3::add(s, vec3::scale(part(x, b, 0), body(&team, b).mass))
            })
        };
        let (phi, phi_dot) = (
            max_abs(&coupling::phi(&team, x)),
            max_abs(&coupling::phi_dot(&team, x)),
        );
        let dcom = norm(vec3::sub(com(x), com(&x0)));
        let dlin = norm(vec3::sub(momentum(&team, x).0, momentum(&team, &x0).0));
        eprintln!(
            "projection: |phi| {phi:.3e}, |phi_dot| {phi_dot:.3e}, CoM moved {dcom:.3e}, momentum {dlin:.3e}"
        );
        assert!(phi <= PROJECTION_TOL && phi_dot < 1e-12);
        assert!(dcom < 1e-12 && dlin < 1e-12);
        assert!(
            norm(vec3::sub(part(x, 0, 0), part(&x0, 0, 0))) > 1e-3,
            "robot 1 should have moved"
        );
    }

    /// Bad parameters and inputs are refused with an error, never a panic, and a refused or failed
    /// `advance` leaves the plant where it was.
    #[test]
    fn bad_input_is_refused() {
        let team = team(9.81);
        let good = PlantParams::new(team, FRICTION);
        let params_err =
            |p: PlantParams| matches!(Plant::new(p, nominal()), Err(PlantError::InvalidParams(_)));
        assert!(params_err(PlantParams { dt: 0.0, ..good }));
        assert!(params_err(PlantParams { dt: 2e-3, ..good }));
        assert!(params_err(PlantParams { dt: f64::NAN, ..good }));
        assert!(params_err(PlantParams {
            grf_delay_s: -1e-3,
            ..good
        }));
        assert!(params_err(PlantParams {
            grf_delay_s: 5.0,
            ..good
        }));
        assert!(params_err(PlantParams {
            grf_lag_s: f64::INFINITY,
            ..good
        }));
        let friction = FrictionParams { mu: -0.1, ..FRICTION };
        assert!(params_err(PlantParams { friction, ..good }));
        let mut x0 = nominal();
        x0[7] = f64::NAN;
        assert_eq!(Plant::new(good, x0).unwrap_err(), PlantError::NonFiniteState);

        let mut plant = Plant::new(good, nominal()).unwrap();
        let feet = stance([[true; LEGS]; ROBOTS]);
        let none = [[V3::zeros(); LEGS]; ROBOTS];
        plant.advance(TICK, &feet, &none, &no_push).unwrap();
        let (x, t) = (*plant.state(), plant.time());
        let mut nan_cmd = none;
        nan_cmd[1][3][0] = f64::NAN;
        assert!(matches!(
            plant.advance(TICK, &feet, &nan_cmd, &no_push),
            Err(PlantError::NonFiniteInput(_))
        ));
        let mut nan_feet = feet;
        nan_feet.feet[0][2][1] = f64::INFINITY;
        assert!(matches!(
            plant.advance(TICK, &nan_feet, &none, &no_push),
            Err(PlantError::NonFiniteInput(_))
        ));
        for d in [0.0, -1.0, 4e-4, f64::NAN, f64::INFINITY] {
            let r = plant.advance(d, &feet, &none, &no_push);
            assert!(matches!(r, Err(PlantError::InvalidDuration(_))), "{d}: {r:?}");
        }
        assert_eq!(
            (*plant.state(), plant.time()),
            (x, t),
            "a refused advance moved the plant"
        );
        let late_nan = |s: f64| {
            if s > t + 0.005 {
                [V3::repeat(f64::NAN); BODIES]
            } else {
                no_push(s)
            }
        };
        assert!(matches!(
            plant.advance(TICK, &feet, &none, &late_nan),
            Err(PlantError::NonFiniteInput(_))
        ));
        // The late push failed partway: the plant stopped at its last good substep, on the manifold.
        assert!(plant.time() > t && plant.time() <= t + 0.0055);
        assert!(max_abs(&coupling::phi(&team, plant.state())) <= PROJECTION_TOL);
        // The next tick catches up with the caller's clock.
        plant.advance(TICK, &feet, &none, &no_push).unwrap();
        assert!((plant.time() - 2.0 * TICK).abs() <= 0.5 * good.dt);
    }
}
