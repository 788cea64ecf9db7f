//! Online estimation of the payload's mass and of its centre of mass along the bar, from the robots' motion
//! and the forces their feet apply — the paper's future work.
//!
//! # Derivation
//!
//! Over one sample interval of length `Δt` take the mean ground reaction forces `f̄ᵢⱼ` (robot `i`, foot
//! `j`: measured where the robot or plant has them, else commanded), and the interval's mean accelerations
//! from the states at its ends, `aᵢ = Δvᵢ/Δt`, `αᵢ = Δωᵢ/Δt` (world frame): the impulse over the interval
//! is exactly `m Δv` whatever happened inside it, so the mean force and the mean acceleration belong
//! together and the estimate needs no differentiating filter.
//!
//! *Each robot* (its mass `m_r` and inertia are known): Newton–Euler gives the wrench the payload applies
//! to it, `λᵢ = (λ_f, λ_τ)`:
//!
//! ```text
//! λ_f,i = m_r (aᵢ − g) − Σⱼ f̄ᵢⱼ
//! λ_τ,i = I_w αᵢ + ωᵢ × I_w ωᵢ − Σⱼ (pᵢⱼ − pᵢ) × f̄ᵢⱼ − sᵢ × λ_f,i       (sᵢ = Rᵢ s, the mount arm)
//! ```
//!
//! *The payload* receives `−λᵢ` at each mount point `qᵢ = pᵢ + sᵢ`. Take the model's payload centre `o`
//! (the point the team state's payload block describes) as the reference, and the true centre of mass at
//! `o + c u`, `u = R_L e_x` the bar's axis and `c` the unknown offset. With `φ = a_o − g` and the
//! rotational terms `I α + ω × I ω` of the model's inertia (scaled with the mass estimate),
//!
//! ```text
//! force:   −Σᵢ λ_f,i                                        = m φ
//! moment:  −Σᵢ [(qᵢ − o) × λ_f,i + λ_τ,i] − (I α + ω × I ω) = (m c) (u × φ)
//! ```
//!
//! neglecting `α × (c u) + ω × (ω × c u)` in the centre's acceleration and `c`'s share of the inertia
//! about `o` (with `c` of centimetres and the payload's rates below 1 rad/s both are below 1 % of `g`).
//! Both equations are linear in `θ = (m, m c)`: five rows per sample (three forces, the moment's two
//! horizontal components: its vertical one, about the yaw the mounts leave free, holds no `c`).
//!
//! *What is observable.* Gravity makes `φ ≈ (0, 0, g)` at any motion, so the mass shows in the vertical
//! force and `m c` in the pitching moment `(u × φ)_y ≈ −g m c`: both are observable standing still, which
//! is also why the estimate never winds up. The inertia is not estimated: the roll and pitch torques are the
//! mounts' own constraint torques, which the robots' angular accelerations measure only through the
//! differences of noisy rates, and the yaw inertia shows only in turning accelerations, which a team that
//! walks along a line hardly has; the model's inertia is scaled with the mass.
//!
//! # Filter
//!
//! The rows are first averaged over a window (`window_s`, a quarter second): the equations are linear in
//! `θ`, so their time averages hold too, and the window's mean acceleration is `Δv/T` over the window — the
//! velocity noise of the samples inside it cancels. Without it, the noise in each sample's `φ` (the
//! regressor itself: 0.02 m/s on the rates makes 1.7 m/s² at 60 Hz) biases the least-squares mass toward
//! zero by `φ²/(φ² + σ²)` (3 % measured on the synthetic motion of the tests).
//!
//! Weighted least squares with exponential forgetting in information form: `A ← ρ A + Σ w h hᵀ`,
//! `b ← ρ b + Σ w y h` with `ρ = exp(−T/τ)` per window, the rows weighted by `1/σ²` of their noise, and a fixed weak
//! prior at the model's values (`A₀`, never forgotten), so `θ = (A + A₀)⁻¹ (b + A₀ θ₀)` always exists.
//! The estimate handed on moves toward it at a bounded rate and stays within bounds; its confidence is the
//! posterior standard deviation `√((A + A₀)⁻¹)` of the mass. Everything is a handful of scalars: no
//! allocation, `no_std`.

use crate::math::rotation::rotation;
use crate::math::vec3::{self, M3, V3};
use crate::model::cost::Weights;
use crate::model::problem::ModelParams;
use crate::model::srb::{SrbParams, SrbState};
use crate::model::team::{state_offset, Stance, TeamParams, LEGS, NX, PAYLOAD, ROBOTS};

/// How the estimator weighs, forgets and limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PayloadFilter {
    /// The published mass stays within `[lo, hi]` (kg).
    pub mass_bounds: [f64; 2],
    /// The published centre-of-mass offset stays within ±this (m).
    pub com_bound_m: f64,
    /// Largest change of the published mass per second (kg/s).
    pub mass_rate_kg_s: f64,
    /// Largest change of the published offset per second (m/s).
    pub com_rate_m_s: f64,
    /// Forgetting time constant (s).
    pub forget_s: f64,
    /// The rows are averaged over windows of this length (s) before they enter the filter (see the
    /// module's "Filter").
    pub window_s: f64,
    /// Noise of one window's force row (N) and moment row (N m), for their weights.
    pub force_sigma_n: f64,
    pub moment_sigma_nm: f64,
    /// Prior standard deviations of the mass (kg) and of the offset (m) at the model's values.
    pub prior_mass_sigma_kg: f64,
    pub prior_com_sigma_m: f64,
}

impl PayloadFilter {
    /// Defaults that converge within a few seconds of walking: a 2 s memory, 5 kg/s.
    pub const DEFAULT: PayloadFilter = PayloadFilter {
        mass_bounds: [1.0, 30.0],
        com_bound_m: 0.3,
        mass_rate_kg_s: 5.0,
        com_rate_m_s: 0.1,
        forget_s: 2.0,
        window_s: 0.25,
        force_sigma_n: 5.0,
        moment_sigma_nm: 3.0,
        prior_mass_sigma_kg: 20.0,
        prior_com_sigma_m: 0.5,
    };

    /// Whether every number is usable: finite, positive where it must be, bounds ordered.
    pub fn valid(&self) -> Result<(), PayloadError> {
        let [lo, hi] = self.mass_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
            return Err(PayloadError::MassBounds);
        }
        let positive = [
            self.com_bound_m,
            self.mass_rate_kg_s,
            self.com_rate_m_s,
            self.forget_s,
            self.window_s,
            self.force_sigma_n,
            self.moment_sigma_nm,
            self.prior_mass_sigma_kg,
            self.prior_com_sigma_m,
        ];
        if positive.iter().all(|v| v.is_finite() && *v > 0.0) {
            Ok(())
        } else {
            Err(PayloadError::Filter)
        }
    }
}

/// Why an estimator could not be made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PayloadError {
    /// `mass_bounds` not finite, not positive or not ordered, or the model's mass outside them.
    MassBounds,
    /// A rate, time constant, bound or noise not finite and positive.
    Filter,
}

/// What the estimator believes; the hosts log it as it is.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PayloadEstimate {
    /// Published mass (kg): within the bounds, rate-limited.
    pub mass_kg: f64,
    /// Published offset of the centre of mass along the bar's axis from the model's (m).
    pub com_offset_m: f64,
    /// Posterior standard deviation of the unlimited mass estimate (kg): the confidence.
    pub mass_sigma_kg: f64,
    /// Samples taken.
    pub samples: u32,
}

/// One sample interval: the team's states at its ends, the mean foot forces over it and the stance.
pub struct PayloadSample<'a> {
    pub dt: f64,
    pub before: &'a [f64; NX],
    pub after: &'a [f64; NX],
    /// Mean force of every foot over the interval, world frame (N); swing feet are not read.
    pub grf: &'a [[V3<f64>; LEGS]; ROBOTS],
    pub stance: &'a Stance,
}

/// The estimator: the model it started from, the filter's sums and the published estimate.
#[derive(Clone, Copy, Debug)]
pub struct PayloadEstimator {
    team: TeamParams,
    /// The cost weights of the model it started from, which [`PayloadEstimator::apply`] scales.
    weights: Weights,
    filter: PayloadFilter,
    /// Information matrix and vector of `θ = (m, m c)`, forgotten; the prior's.
    a: [[f64; 2]; 2],
    b: [f64; 2],
    a0: [f64; 2],
    theta0: [f64; 2],
    /// The current window's rows integrated over time, and its length so far (s).
    window: [([f64; 2], f64); ROWS],
    window_t: f64,
    /// The filter's unlimited estimate of `(m, c)`, which the published one follows.
    target: [f64; 2],
    published: PayloadEstimate,
}

/// Rows per sample: three of force, two of moment.
const ROWS: usize = 5;

impl PayloadEstimator {
    /// Starts at the NMPC's model `model`: its payload (`team.payload`, offset 0) and its cost weights.
    pub fn new(model: &ModelParams, filter: PayloadFilter) -> Result<Self, PayloadError> {
        let team = &model.team;
        filter.valid()?;
        let m0 = team.payload.mass;
        let [lo, hi] = filter.mass_bounds;
        if !(lo..=hi).contains(&m0) {
            return Err(PayloadError::MassBounds);
        }
        let sigma_mc = m0 * filter.prior_com_sigma_m;
        Ok(PayloadEstimator {
            team: *team,
            weights: model.weights,
            filter,
            a: [[0.0; 2]; 2],
            b: [0.0; 2],
            a0: [
                1.0 / (filter.prior_mass_sigma_kg * filter.prior_mass_sigma_kg),
                1.0 / (sigma_mc * sigma_mc),
            ],
            theta0: [m0, 0.0],
            window: [([0.0; 2], 0.0); ROWS],
            window_t: 0.0,
            target: [m0, 0.0],
            published: PayloadEstimate {
                mass_kg: m0,
                com_offset_m: 0.0,
                mass_sigma_kg: filter.prior_mass_sigma_kg,
                samples: 0,
            },
        })
    }

    pub fn estimate(&self) -> PayloadEstimate {
        self.published
    }

    /// The model's payload at the published mass: its inertia scaled by the mass, as the filter assumes.
    pub fn payload_params(&self) -> SrbParams {
        scaled(&self.team.payload, self.published.mass_kg)
    }

    /// Hands the NMPC's `model` the published payload ([`PayloadEstimator::payload_params`]) and the cost
    /// weights for it; nothing else of `model` changes.
    ///
    /// The cost penalizes forces absolutely (FORMULATION.md), so with the weights it started from a model
    /// that weighs more pays more for the same accelerations and plans sluggishly: in MuJoCo a 17.5 kg
    /// estimate with the 5 kg model's weights brakes late on its way back to the line, overshoots it by
    /// 14–19 cm, halts the trot still moving sideways and tips over. Each force's weight is scaled instead
    /// by the squared ratio of the mass it carries in the starting model to the mass it carries now — a
    /// robot's GRFs its own mass and half the payload, each interaction wrench the payload — so that a plan's
    /// accelerations cost what they cost the starting model; at the starting mass the weights are its own
    /// exactly.
    pub fn apply(&self, model: &mut ModelParams) {
        let (m0, m) = (self.team.payload.mass, self.published.mass_kg);
        let robot = self.team.robot.mass;
        let share = |payload: f64| robot + 0.5 * payload;
        let grf = share(m0) / share(m);
        let lambda = m0 / m;
        model.team.payload = self.payload_params();
        model.weights = Weights {
            r_grf: self.weights.r_grf * grf * grf,
            r_lambda: self.weights.r_lambda.map(|r| r * lambda * lambda),
            ..self.weights
        };
    }

    /// Takes one sample; a sample with a non-finite number or a non-positive `dt` is skipped (the
    /// estimate stays). The filter itself moves once a window is full; the published estimate follows its
    /// target at every sample.
    pub fn update(&mut self, s: &PayloadSample) -> PayloadEstimate {
        let Some(rows) = self.rows(s) else {
            return self.published;
        };
        for (acc, (h, y)) in self.window.iter_mut().zip(rows) {
            acc.0[0] += h[0] * s.dt;
            acc.0[1] += h[1] * s.dt;
            acc.1 += y * s.dt;
        }
        self.window_t += s.dt;
        if self.window_t >= self.filter.window_s {
            self.close_window();
        }
        let (f, p) = (&self.filter, &mut self.published);
        p.mass_kg = toward(p.mass_kg, self.target[0], f.mass_rate_kg_s * s.dt);
        p.com_offset_m = toward(p.com_offset_m, self.target[1], f.com_rate_m_s * s.dt);
        p.samples = p.samples.saturating_add(1);
        *p
    }

    /// One filter update from the window's mean rows (`ȳ = h̄ θ` holds as each sample's rows do: they are
    /// linear in `θ`), then a fresh window.
    fn close_window(&mut self) {
        let t = self.window_t;
        let f = self.filter;
        let rho = libm::exp(-t / f.forget_s);
        for r in self.a.iter_mut().flatten() {
            *r *= rho;
        }
        for v in self.b.iter_mut() {
            *v *= rho;
        }
        for (row, (h, y)) in self.window.iter().enumerate() {
            let sigma = if row < 3 {
                f.force_sigma_n
            } else {
                f.moment_sigma_nm
            };
            let w = 1.0 / (sigma * sigma);
            let (h, y) = ([h[0] / t, h[1] / t], y / t);
            for i in 0..2 {
                for j in 0..2 {
                    self.a[i][j] += w * h[i] * h[j];
                }
                self.b[i] += w * h[i] * y;
            }
        }
        self.window = [([0.0; 2], 0.0); ROWS];
        self.window_t = 0.0;
        let m = [
            [self.a[0][0] + self.a0[0], self.a[0][1]],
            [self.a[1][0], self.a[1][1] + self.a0[1]],
        ];
        let r = [
            self.b[0] + self.a0[0] * self.theta0[0],
            self.b[1] + self.a0[1] * self.theta0[1],
        ];
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let theta = [
            (m[1][1] * r[0] - m[0][1] * r[1]) / det,
            (m[0][0] * r[1] - m[1][0] * r[0]) / det,
        ];
        if !(det > 0.0 && theta.iter().all(|v| v.is_finite())) {
            return;
        }
        let [lo, hi] = f.mass_bounds;
        self.target = [
            theta[0].clamp(lo, hi),
            (theta[1] / theta[0].max(lo)).clamp(-f.com_bound_m, f.com_bound_m),
        ];
        self.published.mass_sigma_kg = libm::sqrt(m[1][1] / det);
    }

    /// The sample's rows `(h, y)`: three of force, two of moment; `None` if it is unusable.
    fn rows(&self, s: &PayloadSample) -> Option<[([f64; 2], f64); ROWS]> {
        let finite = |v: &[f64]| v.iter().all(|e| e.is_finite());
        let usable = s.dt.is_finite()
            && s.dt > 0.0
            && finite(s.before)
            && finite(s.after)
            && s.grf.iter().flatten().all(|f| finite(f.as_slice()));
        if !usable {
            return None;
        }
        let team = &self.team;
        let g = V3::new(0.0, 0.0, -team.gravity);
        let mid: [f64; NX] = core::array::from_fn(|i| 0.5 * (s.before[i] + s.after[i]));
        // (mean acceleration, mean angular acceleration) of body b over the interval.
        let accel = |b: usize| {
            let (x0, x1) = (
                SrbState::from_slice(&s.before[state_offset(b)..]),
                SrbState::from_slice(&s.after[state_offset(b)..]),
            );
            (
                vec3::scale(vec3::sub(x1.v, x0.v), 1.0 / s.dt),
                vec3::scale(vec3::sub(x1.omega, x0.omega), 1.0 / s.dt),
            )
        };
        let load = SrbState::from_slice(&mid[state_offset(PAYLOAD)..]);
        let mut force = V3::zeros();
        let mut moment = V3::zeros();
        for i in 0..ROBOTS {
            let xi = SrbState::from_slice(&mid[state_offset(i)..]);
            let r = rotation(xi.theta);
            let (a, alpha) = accel(i);
            let arm = vec3::mul(&r, team.robot_mount);
            let mut feet_f = V3::zeros();
            let mut feet_tau = V3::zeros();
            for leg in 0..LEGS {
                if s.stance.contact[i][leg] {
                    let f = s.grf[i][leg];
                    feet_f = vec3::add(feet_f, f);
                    feet_tau = vec3::add(feet_tau, vec3::cross(vec3::sub(s.stance.feet[i][leg], xi.p), f));
                }
            }
            let lf = vec3::sub(vec3::scale(vec3::sub(a, g), team.robot.mass), feet_f);
            let spin = rigid_body_torque(&team.robot, &r, xi.omega, alpha);
            let lt = vec3::sub(vec3::sub(spin, feet_tau), vec3::cross(arm, lf));
            let q = vec3::add(xi.p, arm);
            force = vec3::sub(force, lf);
            moment = vec3::sub(moment, vec3::add(vec3::cross(vec3::sub(q, load.p), lf), lt));
        }
        let rl = rotation(load.theta);
        let (a_o, alpha_l) = accel(PAYLOAD);
        let payload = scaled(&team.payload, self.published.mass_kg);
        moment = vec3::sub(moment, rigid_body_torque(&payload, &rl, load.omega, alpha_l));
        let phi = vec3::sub(a_o, g);
        let u = V3::new(rl[(0, 0)], rl[(1, 0)], rl[(2, 0)]);
        let ux = vec3::cross(u, phi);
        Some([
            ([phi[0], 0.0], force[0]),
            ([phi[1], 0.0], force[1]),
            ([phi[2], 0.0], force[2]),
            ([0.0, ux[0]], moment[0]),
            ([0.0, ux[1]], moment[1]),
        ])
    }
}

/// `I_w α + ω × I_w ω` of a body with rotation `r` (world-frame `ω`, `α`).
fn rigid_body_torque(body: &SrbParams, r: &M3<f64>, omega: V3<f64>, alpha: V3<f64>) -> V3<f64> {
    let inertia_w = |v: V3<f64>| vec3::mul(r, vec3::mul_const(&body.inertia_body, vec3::mul_t(r, v)));
    vec3::add(inertia_w(alpha), vec3::cross(omega, inertia_w(omega)))
}

/// `body` at another mass, its inertia scaled alike (the same shape, denser or lighter).
fn scaled(body: &SrbParams, mass: f64) -> SrbParams {
    let k = mass / body.mass;
    SrbParams {
        mass,
        inertia_body: body.inertia_body * k,
        inertia_body_inv: body.inertia_body_inv / k,
    }
}

/// `from` moved toward `to` by at most `step`.
fn toward(from: f64, to: f64, step: f64) -> f64 {
    from + (to - from).clamp(-step, step)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::team::{self, NU};

    fn team(payload_mass: f64) -> TeamParams {
        TeamParams {
            robot: SrbParams::diagonal(15.2, [0.107, 0.098, 0.024]).unwrap(),
            robot_mount: V3::new(0.0, 0.0, 0.1),
            payload: SrbParams::diagonal(payload_mass, [0.0542, 0.2833, 0.3042]).unwrap(),
            payload_mounts: [V3::new(0.5, 0.0, 0.0), V3::new(-0.5, 0.0, 0.0)],
            gravity: 9.81,
            ts: 1.0 / 60.0,
            integrator: team::Integrator::Euler,
        }
    }

    fn model(payload_mass: f64) -> ModelParams {
        ModelParams::paper(team(payload_mass), 0.5)
    }

    /// Deterministic noise in (−1, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    /// Synthetic motion with known truth, every body a rigid body and every mount rigid: the payload (true
    /// mass, centre `c` along the bar from the model's, i.e. its mounts at `m − c e_x`) moves under the
    /// interaction wrenches (its weight shared by the lever rule, plus cosines: from rest a cosine force
    /// sways a body without drifting it away) through `team::payload_accelerations`; each robot rides on
    /// its mount (its attitude the payload's, yaw included), and its four feet, fixed on the floor, apply
    /// the least-norm forces its Newton–Euler equations need. Integrated at 1 kHz (explicit Euler, the
    /// attitude through the Euler-rate matrix), sampled every 17 ms with the mean foot forces; the state
    /// handed to the estimator is the model's centre `o = CoM − c u` with white noise of `noise` on every
    /// velocity and rate. Returns the estimate after every sample, for `seconds`.
    pub(super) fn sway(
        true_mass: f64,
        c: f64,
        model_mass: f64,
        noise: f64,
        seconds: f64,
    ) -> std::vec::Vec<PayloadEstimate> {
        use crate::math::linalg::{cholesky, cholesky_solve};
        use crate::math::rotation::euler_rate_matrix;
        let mut truth = team(true_mass);
        truth.payload_mounts = truth.payload_mounts.map(|m| vec3::sub(m, V3::new(c, 0.0, 0.0)));
        let mut est = PayloadEstimator::new(&model(model_mass), PayloadFilter::DEFAULT).unwrap();
        let mut rng = Lcg(7);
        let (r_b, p) = (&truth.robot, PAYLOAD);
        let mut xl = [0.0; 12];
        xl[2] = 0.38;
        // Robot i's CoM, a point of the payload's frame: d_i = mount − robot mount arm.
        let d: [V3<f64>; ROBOTS] =
            core::array::from_fn(|i| vec3::sub(truth.payload_mounts[i], truth.robot_mount));
        let feet: [[V3<f64>; LEGS]; ROBOTS] = core::array::from_fn(|i| {
            [(0.19, -0.14), (0.19, 0.14), (-0.19, -0.14), (-0.19, 0.14)]
                .map(|(fx, fy)| V3::new(d[i][0] + fx, fy, 0.0))
        });
        let stance = Stance {
            contact: [[true; LEGS]; ROBOTS],
            feet,
        };
        // The team state of the truth (robots riding on the payload) and the robots' accelerations.
        let team_state = |xl: &[f64; 12], al: V3<f64>, alpha: V3<f64>| {
            let l = SrbState::from_slice(&xl[..]);
            let r = rotation(l.theta);
            let mut x = [0.0; NX];
            x[state_offset(p)..state_offset(p) + 12].copy_from_slice(xl);
            let acc: [(V3<f64>, V3<f64>); ROBOTS] = core::array::from_fn(|i| {
                let arm = vec3::mul(&r, d[i]);
                let o = state_offset(i);
                let (pi, vi) = (vec3::add(l.p, arm), vec3::add(l.v, vec3::cross(l.omega, arm)));
                x[o..o + 3].copy_from_slice(pi.as_slice());
                x[o + 3..o + 6].copy_from_slice(l.theta.as_slice());
                x[o + 6..o + 9].copy_from_slice(vi.as_slice());
                x[o + 9..o + 12].copy_from_slice(l.omega.as_slice());
                let a = vec3::add(
                    al,
                    vec3::add(
                        vec3::cross(alpha, arm),
                        vec3::cross(l.omega, vec3::cross(l.omega, arm)),
                    ),
                );
                (a, alpha)
            });
            (x, acc)
        };
        let observed = |x: &[f64; NX], rng: &mut Lcg| {
            let mut y = *x;
            let o = state_offset(p);
            let l = SrbState::from_slice(&x[o..]);
            let cu = vec3::scale(vec3::mul(&rotation(l.theta), V3::new(1.0, 0.0, 0.0)), c);
            let w = vec3::cross(l.omega, cu);
            for k in 0..3 {
                y[o + k] -= cu[k];
                y[o + 6 + k] -= w[k];
            }
            for b in 0..3 {
                for k in 6..12 {
                    y[state_offset(b) + k] += noise * rng.next();
                }
            }
            y
        };
        let (dt, per_sample) = (1e-3, 17);
        let mut out = std::vec::Vec::new();
        let mut seen = observed(&team_state(&xl, V3::zeros(), V3::zeros()).0, &mut rng);
        let mut t = 0.0;
        let g = V3::new(0.0, 0.0, -9.81);
        while t < seconds {
            let mut grf_sum = [[V3::zeros(); LEGS]; ROBOTS];
            for _ in 0..per_sample {
                let (c7, c5, c3) = (libm::cos(7.0 * t), libm::cos(5.0 * t), libm::cos(3.0 * t));
                let mut u = [0.0; NU];
                for i in 0..ROBOTS {
                    let share = 0.5 + if i == 0 { c } else { -c };
                    let lo = team::lambda_offset(i);
                    u[lo] = 2.0 * c3;
                    u[lo + 1] = 1.0 * c5;
                    u[lo + 2] = -share * true_mass * 9.81 * (1.0 + 0.05 * c7);
                    u[lo + 3] = 0.05 * c5;
                    u[lo + 4] = 0.08 * c3;
                }
                let (al, alpha) = team::payload_accelerations(&truth, &xl, &u);
                let (x, acc) = team_state(&xl, al, alpha);
                for i in 0..ROBOTS {
                    // The robot's Newton–Euler: what its feet must give.
                    let xi = SrbState::from_slice(&x[state_offset(i)..]);
                    let r = rotation(xi.theta);
                    let lo = team::lambda_offset(i);
                    let lf = V3::new(u[lo], u[lo + 1], u[lo + 2]);
                    let lt = V3::new(u[lo + 3], u[lo + 4], 0.0);
                    let force = vec3::sub(vec3::scale(vec3::sub(acc[i].0, g), r_b.mass), lf);
                    let torque = vec3::sub(
                        vec3::sub(
                            rigid_body_torque(r_b, &r, xi.omega, acc[i].1),
                            vec3::cross(vec3::mul(&r, truth.robot_mount), lf),
                        ),
                        lt,
                    );
                    // Least-norm foot forces f (12) with G f = (force, torque): f = Gᵀ (G Gᵀ)⁻¹ b.
                    let arms = feet[i].map(|q| vec3::sub(q, xi.p));
                    let col = |leg: usize, k: usize| -> [f64; 6] {
                        let e = V3::new(
                            (k == 0) as u8 as f64,
                            (k == 1) as u8 as f64,
                            (k == 2) as u8 as f64,
                        );
                        let m = vec3::cross(arms[leg], e);
                        [e[0], e[1], e[2], m[0], m[1], m[2]]
                    };
                    let mut ggt = [[0.0; 6]; 6];
                    for leg in 0..LEGS {
                        for k in 0..3 {
                            let g = col(leg, k);
                            for a in 0..6 {
                                for b in 0..6 {
                                    ggt[a][b] += g[a] * g[b];
                                }
                            }
                        }
                    }
                    assert!(cholesky(6, &mut ggt));
                    let mut y = [force[0], force[1], force[2], torque[0], torque[1], torque[2]];
                    cholesky_solve(6, &ggt, &mut y);
                    for leg in 0..LEGS {
                        let f: [f64; 3] =
                            core::array::from_fn(|k| col(leg, k).iter().zip(&y).map(|(a, b)| a * b).sum());
                        grf_sum[i][leg] = vec3::add(grf_sum[i][leg], V3::new(f[0], f[1], f[2]));
                    }
                }
                let l = SrbState::from_slice(&xl[..]);
                let thdot = vec3::mul(&euler_rate_matrix(l.theta), l.omega);
                for k in 0..3 {
                    xl[k] += dt * l.v[k];
                    xl[3 + k] += dt * thdot[k];
                    xl[6 + k] += dt * al[k];
                    xl[9 + k] += dt * alpha[k];
                }
                t += dt;
            }
            let now = observed(&team_state(&xl, V3::zeros(), V3::zeros()).0, &mut rng);
            let grf = grf_sum.map(|r| r.map(|f| vec3::scale(f, 1.0 / per_sample as f64)));
            out.push(est.update(&PayloadSample {
                dt: per_sample as f64 * dt,
                before: &seen,
                after: &now,
                grf: &grf,
                stance: &stance,
            }));
            seen = now;
        }
        out
    }

    /// When the published mass first comes within 10 % of `truth` and stays there (s).
    fn within_ten_percent(out: &[PayloadEstimate], truth: f64, dt: f64) -> Option<f64> {
        let last_out = out.iter().rposition(|e| (e.mass_kg - truth).abs() > 0.1 * truth);
        match last_out {
            None => Some(0.0),
            Some(k) if k + 1 < out.len() => Some((k + 1) as f64 * dt),
            Some(_) => None,
        }
    }

    #[test]
    fn mass_and_offset_converge_on_synthetic_motion() {
        let out = sway(15.0, 0.08, 5.0, 0.0, 4.0);
        let last = out.last().unwrap();
        assert!((last.mass_kg - 15.0).abs() < 0.01 * 15.0, "{last:?}");
        assert!((last.com_offset_m - 0.08).abs() < 0.002, "{last:?}");
        let t = within_ten_percent(&out, 15.0, 17e-3).unwrap();
        assert!(t < 2.5, "within 10 % after {t} s");
    }

    #[test]
    fn noisy_rates_still_give_the_mass_within_ten_percent_in_three_seconds() {
        let out = sway(15.0, -0.05, 5.0, 0.02, 4.0);
        let t = within_ten_percent(&out, 15.0, 17e-3).unwrap();
        assert!(t < 3.0, "within 10 % after {t} s");
        let last = out.last().unwrap();
        assert!((last.mass_kg - 15.0).abs() < 0.02 * 15.0, "{last:?}");
        assert!((last.com_offset_m + 0.05).abs() < 0.005, "{last:?}");
        assert!(last.mass_sigma_kg < 0.5, "{last:?}");
    }

    #[test]
    fn the_published_mass_is_rate_limited_and_bounded() {
        let out = sway(25.0, 0.0, 5.0, 0.0, 1.0);
        assert!(
            out.last().unwrap().mass_kg > 8.0,
            "the estimate moves: {:?}",
            out.last()
        );
        for w in out.windows(2) {
            assert!(w[1].mass_kg - w[0].mass_kg <= 5.0 * 17e-3 + 1e-12);
        }
        let mut filter = PayloadFilter::DEFAULT;
        filter.mass_bounds = [1.0, 12.0];
        let mut est = PayloadEstimator::new(&model(5.0), filter).unwrap();
        let x = [0.0; NX];
        let stance = Stance {
            contact: [[true; LEGS]; ROBOTS],
            feet: [[V3::zeros(); LEGS]; ROBOTS],
        };
        // Feet holding up far more than the robots: a heavy payload, which the bound caps.
        let grf = [[V3::new(0.0, 0.0, 200.0); LEGS]; ROBOTS];
        for _ in 0..2000 {
            est.update(&PayloadSample {
                dt: 0.01,
                before: &x,
                after: &x,
                grf: &grf,
                stance: &stance,
            });
        }
        assert_eq!(est.estimate().mass_kg, 12.0);
    }

    /// The model handed on carries the published mass, and weights under which each force costs per kilogram
    /// it carries what it cost the starting model: the starting weights exactly at the starting mass.
    #[test]
    fn the_model_takes_the_mass_and_weights_per_kilogram_carried() {
        let start = model(5.0);
        let est = PayloadEstimator::new(&start, PayloadFilter::DEFAULT).unwrap();
        let mut m = start;
        est.apply(&mut m);
        assert_eq!(m, start);
        let heavy = 15.0;
        let mut est = est;
        est.published.mass_kg = heavy;
        let mut m = start;
        est.apply(&mut m);
        assert_eq!(m.team.payload.mass, heavy);
        let robot = start.team.robot.mass;
        // A robot's GRFs hold the robot and half the payload; a wrench the payload.
        let grf = (robot + 2.5) / (robot + 0.5 * heavy);
        assert!(
            (m.weights.r_grf - 20.0 * grf * grf).abs() < 1e-12,
            "{:?}",
            m.weights
        );
        let r0 = start.weights.r_lambda;
        for (r, r0) in m.weights.r_lambda.iter().zip(r0) {
            assert!(
                (r - r0 * (5.0 / heavy) * (5.0 / heavy)).abs() < 1e-9 * r0,
                "{:?}",
                m.weights
            );
        }
        assert_eq!(
            (m.weights.q, m.weights.terminal_factor),
            (start.weights.q, start.weights.terminal_factor)
        );
        assert_eq!(
            (m.friction, m.cbf, m.team.robot),
            (start.friction, start.cbf, start.team.robot)
        );
    }

    #[test]
    fn bad_filters_and_samples_are_refused() {
        let mut f = PayloadFilter::DEFAULT;
        f.mass_bounds = [10.0, 2.0];
        assert_eq!(
            PayloadEstimator::new(&model(5.0), f).err(),
            Some(PayloadError::MassBounds)
        );
        f.mass_bounds = [6.0, 20.0];
        assert_eq!(
            PayloadEstimator::new(&model(5.0), f).err(),
            Some(PayloadError::MassBounds)
        );
        let mut f = PayloadFilter::DEFAULT;
        f.forget_s = f64::NAN;
        assert_eq!(
            PayloadEstimator::new(&model(5.0), f).err(),
            Some(PayloadError::Filter)
        );
        let mut est = PayloadEstimator::new(&model(5.0), PayloadFilter::DEFAULT).unwrap();
        let mut x = [0.0; NX];
        x[3] = f64::NAN;
        let stance = Stance {
            contact: [[true; LEGS]; ROBOTS],
            feet: [[V3::zeros(); LEGS]; ROBOTS],
        };
        let grf = [[V3::zeros(); LEGS]; ROBOTS];
        let before = est.estimate();
        let after = est.update(&PayloadSample {
            dt: 0.01,
            before: &x,
            after: &x,
            grf: &grf,
            stance: &stance,
        });
        assert_eq!(before, after);
    }
}
