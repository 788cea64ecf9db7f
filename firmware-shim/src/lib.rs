//! tandem-firmware: the core on a Cortex-M — the smoke run of the team model (Cortex-M4F) and the whole
//! controller ([`controller`], Cortex-M7).
//!
//! The library holds everything that is not board glue: a fixed, non-trivial evaluation point of the team
//! model ([`smoke_case`]), the numbers computed there ([`evaluate`]: one step of the discrete dynamics, its
//! Jacobian with respect to `(x, u)` through dual numbers, the coupling residual) and their printing
//! ([`write_report`]). `main.rs` sends the report through ARM semihosting on the target and to stdout on the
//! host, so the firmware's output can be compared number by number with the host's.
//!
//! Report format: one value per line, `label = value`, with `value` in Rust's `{:e}` form (shortest
//! representation that parses back to the same `f64`). Labels are `x_next[i]`, `jac[o][i]` and
//! `coupling[k]`, in that order. Lines starting with `#` are comments.
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]

pub mod controller;
pub mod hil;

use core::fmt::{self, Write};

use tandem_core::math::dual::{self, Dual};
use tandem_core::math::scalar::Scalar;
use tandem_core::math::vec3::V3;
use tandem_core::model::coupling::{self, Baumgarte, NPHI};
use tandem_core::model::srb::{SrbError, SrbParams};
use tandem_core::model::team::{self, Integrator, Stance, TeamParams, BODIES, LEGS, NU, NX, ROBOTS};

/// Inputs of the Jacobian: the state followed by the stage input.
pub const NZ: usize = NX + NU;
/// Directions carried per dual-number pass (seven passes over the model for the 70 columns). `Dual<K>` is
/// `8 (K + 1)` bytes and the model's temporaries scale with it: the measured stack high-water mark under QEMU
/// is about 30 KB + 5 KB per direction (80 KB at 10, of which 21 KB is the report's own [`Evaluation`]).
pub const JAC_CHUNK: usize = 10;
/// Numbers in the report: `x_next`, the Jacobian, the coupling residual.
pub const REPORT_VALUES: usize = NX + NX * NZ + NPHI;

/// The evaluation point: model, contact phase, state and input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmokeCase {
    pub params: TeamParams,
    pub stance: Stance,
    pub x: [f64; NX],
    pub u: [f64; NU],
}

/// The numbers the smoke run computes at a [`SmokeCase`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Evaluation {
    /// `F(x, u)` evaluated in `f64`.
    pub x_next: [f64; NX],
    /// `F(x, u)` as returned by the dual-number pass (must equal `x_next`).
    pub x_next_dual: [f64; NX],
    /// `jac[o][i] = ∂F_o/∂z_i` with `z = (x, u)`.
    pub jac: [[f64; NZ]; NX],
    /// `φ̈ + k_d φ̇ + k_p φ` with zero Baumgarte gains.
    pub coupling: [f64; NPHI],
}

/// The model numbers of `shared/instances/standstill.json` (Go2-sized robots, 5 kg payload on mounts ±0.5 m
/// along the payload's x-axis), forward Euler as in the instance.
pub fn team_params() -> Result<TeamParams, SrbError> {
    Ok(TeamParams {
        robot: SrbParams::diagonal(15.0, [0.11, 0.25, 0.28])?,
        robot_mount: V3::new(0.0, 0.0, 0.1),
        payload: SrbParams::diagonal(
            5.0,
            [0.05416666666666667, 0.28333333333333344, 0.3041666666666667],
        )?,
        payload_mounts: [V3::new(0.5, 0.0, 0.0), V3::new(-0.5, 0.0, 0.0)],
        gravity: 9.81,
        ts: 0.016666666666666666,
        integrator: Integrator::Euler,
    })
}

/// Per body (robot 1, robot 2, payload): position (m), ZYX Euler angles (rad), linear velocity (m/s),
/// angular velocity (rad/s, world frame).
#[rustfmt::skip]
const BODY_STATES: [[[f64; 3]; 4]; BODIES] = [
    [[0.52, 0.03, 0.29], [0.05, -0.04, 0.12], [0.31, 0.04, -0.02], [0.15, -0.25, 0.35]],
    [[-0.47, 0.08, 0.27], [-0.03, 0.06, 0.09], [0.28, 0.07, 0.01], [-0.12, 0.18, 0.3]],
    [[0.02, 0.05, 0.39], [0.02, 0.03, 0.11], [0.3, 0.05, -0.01], [0.05, 0.1, 0.32]],
];

/// Trot phase: FL and RR (legs 1 and 2) in stance on both robots.
const CONTACT: [[bool; LEGS]; ROBOTS] = [[false, true, true, false]; ROBOTS];

/// `FEET[robot][leg]` (FR, FL, RR, RL), world frame (m): near the nominal stance of the instance, uneven.
#[rustfmt::skip]
const FEET: [[[f64; 3]; LEGS]; ROBOTS] = [
    [[0.71, -0.13, 0.0], [0.70, 0.16, 0.01], [0.32, -0.15, -0.005], [0.31, 0.13, 0.0]],
    [[-0.29, -0.12, 0.0], [-0.30, 0.15, 0.008], [-0.68, -0.14, 0.0], [-0.69, 0.16, -0.004]],
];

/// `GRFS[robot][leg]` (N): the stance feet carry the weight, the swing feet get small forces that must have
/// no effect.
#[rustfmt::skip]
const GRFS: [[[f64; 3]; LEGS]; ROBOTS] = [
    [[3.1, -1.2, 11.0], [9.5, 4.2, 101.0], [-6.3, 2.4, 96.5], [1.7, 0.9, 8.0]],
    [[-2.2, 1.4, 9.0], [7.8, -3.1, 94.0], [-4.9, -2.7, 99.5], [2.6, -0.8, 12.0]],
];

/// Interaction wrenches `λⁱᴸ = (fx, fy, fz, τx, τy)` (N, N·m): the robots push the payload up.
const LAMBDAS: [[f64; 5]; ROBOTS] = [[-4.5, 1.8, -24.0, 0.7, -1.1], [3.9, -2.3, -26.5, -0.6, 0.9]];

/// The fixed evaluation point: all three bodies tilted, moving and rotating (not on the coupling manifold,
/// so the residual is a genuine nonzero number); a trot phase with FL and RR in stance on both robots;
/// every GRF (swing feet included, whose columns of the Jacobian must then be zero) and both interaction
/// wrenches nonzero.
pub fn smoke_case() -> Result<SmokeCase, SrbError> {
    let params = team_params()?;
    let mut x = [0.0; NX];
    for (body, parts) in BODY_STATES.iter().enumerate() {
        let o = team::state_offset(body);
        for (k, part) in parts.iter().enumerate() {
            x[o + 3 * k..o + 3 * k + 3].copy_from_slice(part);
        }
    }
    let mut u = [0.0; NU];
    for i in 0..ROBOTS {
        for leg in 0..LEGS {
            let o = team::grf_offset(i, leg);
            u[o..o + 3].copy_from_slice(&GRFS[i][leg]);
        }
        let o = team::lambda_offset(i);
        u[o..o + 5].copy_from_slice(&LAMBDAS[i]);
    }
    let stance = Stance {
        contact: CONTACT,
        feet: FEET.map(|robot| robot.map(V3::from)),
    };
    Ok(SmokeCase { params, stance, x, u })
}

impl Evaluation {
    /// All zeros, to be filled by [`evaluate_into`].
    pub const ZERO: Evaluation = Evaluation {
        x_next: [0.0; NX],
        x_next_dual: [0.0; NX],
        jac: [[0.0; NZ]; NX],
        coupling: [0.0; NPHI],
    };
}

/// `F` as a function of the stacked `z = (x, u)`, for the Jacobian driver.
///
/// Kept out of line so that its temporaries get their own frame rather than widening the caller's.
#[inline(never)]
fn discrete_z(params: &TeamParams, stance: &Stance, z: &[Dual<JAC_CHUNK>; NZ]) -> [Dual<JAC_CHUNK>; NX] {
    // Borrow the two halves in place (NX + NU = NZ, so both chunks always exist; the NaN fallback is
    // unreachable and would be caught by the report's check of the values against the f64 pass).
    match z.split_first_chunk::<NX>() {
        Some((x, rest)) => match rest.first_chunk::<NU>() {
            Some(u) => team::discrete(params, stance, x, u),
            None => [Dual::c(f64::NAN); NX],
        },
        None => [Dual::c(f64::NAN); NX],
    }
}

/// Everything the report prints, at `case`, written into `out` (no large temporaries on the stack beside
/// `out` itself, which matters on a microcontroller).
pub fn evaluate_into(case: &SmokeCase, out: &mut Evaluation) {
    let (params, stance) = (&case.params, &case.stance);
    out.x_next = team::discrete(params, stance, &case.x, &case.u);
    let z: [f64; NZ] = core::array::from_fn(|i| if i < NX { case.x[i] } else { case.u[i - NX] });
    out.x_next_dual = dual::jacobian(|z| discrete_z(params, stance, z), &z, &mut out.jac);
    out.coupling = coupling::residual(params, &Baumgarte::default(), stance, &case.x, &case.u);
}

/// Everything the report prints, at `case`.
pub fn evaluate(case: &SmokeCase) -> Evaluation {
    let mut out = Evaluation::ZERO;
    evaluate_into(case, &mut out);
    out
}

/// Print the report of [`evaluate`] at [`smoke_case`], one `label = value` line per number.
///
/// Fails (after writing an `# error` line) if the model parameters are refused or the dual-number pass
/// disagrees with the plain `f64` evaluation.
pub fn write_report(w: &mut impl Write) -> fmt::Result {
    let case = match smoke_case() {
        Ok(c) => c,
        Err(e) => {
            writeln!(w, "# error: model parameters refused: {e:?}")?;
            return Err(fmt::Error);
        }
    };
    let mut ev = Evaluation::ZERO;
    evaluate_into(&case, &mut ev);
    for (i, v) in ev.x_next.iter().enumerate() {
        writeln!(w, "x_next[{i}] = {v:e}")?;
    }
    for (o, row) in ev.jac.iter().enumerate() {
        for (i, v) in row.iter().enumerate() {
            writeln!(w, "jac[{o}][{i}] = {v:e}")?;
        }
    }
    for (k, v) in ev.coupling.iter().enumerate() {
        writeln!(w, "coupling[{k}] = {v:e}")?;
    }
    if ev.x_next_dual != ev.x_next {
        writeln!(w, "# error: dual-number values differ from the f64 evaluation")?;
        return Err(fmt::Error);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report() -> String {
        let mut s = String::new();
        write_report(&mut s).expect("report");
        s
    }

    #[test]
    fn report_has_every_number_once_and_parses_back() {
        let s = report();
        let ev = evaluate(&smoke_case().expect("case"));
        let lines: Vec<&str> = s.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(lines.len(), REPORT_VALUES);
        assert_eq!(REPORT_VALUES, 36 + 36 * 70 + 10);
        let flat: Vec<f64> = ev
            .x_next
            .iter()
            .chain(ev.jac.iter().flatten())
            .chain(ev.coupling.iter())
            .copied()
            .collect();
        for (line, want) in lines.iter().zip(&flat) {
            let (_, v) = line.split_once(" = ").expect("label = value");
            let got: f64 = v.parse().expect("float");
            assert_eq!(got.to_bits(), want.to_bits(), "{line}");
        }
        assert!(lines[0].starts_with("x_next[0] = "));
        assert!(lines[NX].starts_with("jac[0][0] = "));
        assert!(lines[NX + 12 * NZ + 40].starts_with("jac[12][40] = "));
        assert!(lines[REPORT_VALUES - 1].starts_with("coupling[9] = "));
    }

    /// The point is non-trivial: nonzero coupling residual on every row, moving bodies, and the Jacobian
    /// has zero columns exactly for the swing feet's GRFs.
    #[test]
    fn case_is_not_trivial() {
        let case = smoke_case().expect("case");
        let ev = evaluate(&case);
        assert!(ev.coupling.iter().all(|c| c.abs() > 1e-6), "{:?}", ev.coupling);
        assert!(ev.x_next.iter().zip(&case.x).all(|(a, b)| a != b));
        for i in 0..ROBOTS {
            for leg in 0..LEGS {
                let o = NX + team::grf_offset(i, leg);
                let zero = (0..3).all(|c| ev.jac.iter().all(|row| row[o + c] == 0.0));
                assert_eq!(zero, !case.stance.contact[i][leg], "robot {i} leg {leg}");
            }
        }
        // ∂x_next/∂x has the identity on its diagonal plus O(ts) terms.
        for k in 0..NX {
            assert!((ev.jac[k][k] - 1.0).abs() < 0.1, "{k}: {}", ev.jac[k][k]);
        }
    }

    /// The chunked Jacobian agrees with a central difference (a sanity check of the seeding, not a
    /// replacement for the dual numbers).
    #[test]
    fn jacobian_matches_central_differences() {
        let case = smoke_case().expect("case");
        let ev = evaluate(&case);
        let h = 1e-6;
        for i in 0..NZ {
            let (mut zp, mut zm) = ((case.x, case.u), (case.x, case.u));
            if i < NX {
                zp.0[i] += h;
                zm.0[i] -= h;
            } else {
                zp.1[i - NX] += h;
                zm.1[i - NX] -= h;
            }
            let fp = team::discrete(&case.params, &case.stance, &zp.0, &zp.1);
            let fm = team::discrete(&case.params, &case.stance, &zm.0, &zm.1);
            for o in 0..NX {
                let fd = (fp[o] - fm[o]) / (2.0 * h);
                let d = ev.jac[o][i];
                assert!(
                    (fd - d).abs() <= 1e-6 * (1.0 + d.abs()),
                    "jac[{o}][{i}]: {d} vs {fd}"
                );
            }
        }
    }
}
