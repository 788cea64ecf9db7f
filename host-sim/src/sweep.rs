//! `tandem-sim sweep`: Monte Carlo robustness of a scenario (exp1 by default) over the true payload mass
//! (the controller's model fixed, or estimated online: [`SweepConfig::estimate`]), push magnitude and random
//! obstacle layouts, on the SRB plant or MuJoCo's ([`SweepPlant`]). Every run is the closed loop of
//! [`crate::run`] or of the MuJoCo plant; a run succeeds when the team reaches the goal, nobody falls, no
//! `h` goes negative (under a push: none below −5 cm, none negative for 0.5 s or longer) and, on a full-order
//! plant, no joint torque is demanded by the WBC beyond its limit before any clamp.

use crate::noise::Rng;
use crate::run::{run, ControllerKind, RunOutput};
use anyhow::{Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use tandem_mission::scenario::{Body, Noise, Obstacle, Push, Scenario};

/// What one sweep varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// True payload mass (kg).
    Mass,
    /// Sideways push on robot 2 over 0.2 s (N).
    Push,
    /// A random obstacle layout (the value is the layout's index).
    Layout,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Mass => "mass",
            Kind::Push => "push",
            Kind::Layout => "layout",
        }
    }
}

/// One run of the sweep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Case {
    pub kind: Kind,
    pub value: f64,
    pub seed: u64,
    /// The payload estimated online (`[controller] estimate_payload`).
    pub estimate: bool,
}

/// Which plant a sweep's runs integrate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SweepPlant {
    Srb,
    /// MuJoCo with a WBC per robot (feature `mujoco`).
    #[cfg(feature = "mujoco")]
    Mujoco,
}

/// How far a push may take a body into a margin and how long, for its run to count (exp3's criterion).
pub const PUSH_H_FLOOR_M: f64 = -0.05;
pub const PUSH_H_LONGEST_S: f64 = 0.5;

/// The outcome of one case: a row of `sweep.csv`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Outcome {
    pub kind: Kind,
    pub value: f64,
    pub seed: u64,
    pub estimate: bool,
    pub success: bool,
    pub reached_goal: bool,
    /// `h` within the case's criterion (no margin breached; under a push, [`PUSH_H_FLOOR_M`] and
    /// [`PUSH_H_LONGEST_S`]).
    pub safe: bool,
    pub final_distance_to_goal_m: f64,
    pub min_h_m: Option<f64>,
    pub longest_h_negative_s: f64,
    pub relaxed_steps: usize,
    pub solve_ms_median: f64,
    /// On a full-order plant: the largest joint torque the WBC demanded over its limit (1 at the limit).
    pub torque_demand_ratio: Option<f64>,
    /// With the payload estimated: the estimate at the end (kg).
    pub final_mass_estimate_kg: Option<f64>,
    /// Why the case could not run, or stopped early (a robot fell); such a case counts as a failure.
    pub error: Option<String>,
}

pub struct SweepConfig {
    pub base: Scenario,
    pub masses: Vec<f64>,
    pub pushes: Vec<f64>,
    pub layouts: usize,
    /// Runs per swept value, each with its own noise seed.
    pub seeds: u64,
    pub noise: Noise,
    pub jobs: usize,
    pub plant: SweepPlant,
    /// The settings of `[controller] estimate_payload` every case runs with (both: a pair of runs).
    pub estimate: Vec<bool>,
}

/// Sensor noise of a sweep's runs, so that seeds differ: a millimetre, two milliradians, a centimetre per
/// second and 0.02 rad/s (roughly what a good legged-robot state estimator achieves).
pub fn default_noise() -> Noise {
    Noise {
        position_m: 0.001,
        angle_rad: 0.002,
        velocity_mps: 0.01,
        rate_radps: 0.02,
    }
}

impl SweepConfig {
    pub fn cases(&self) -> Vec<Case> {
        let values = [
            (Kind::Mass, self.masses.clone()),
            (Kind::Push, self.pushes.clone()),
            (Kind::Layout, (0..self.layouts).map(|i| i as f64).collect()),
        ];
        let mut cases = Vec::new();
        for (kind, vs) in values {
            for v in vs {
                for s in 0..self.seeds {
                    for &estimate in &self.estimate {
                        cases.push(Case {
                            kind,
                            value: v,
                            seed: self.base.seed + s,
                            estimate,
                        });
                    }
                }
            }
        }
        cases
    }

    /// The scenario of one case.
    pub fn scenario(&self, case: &Case) -> Result<Scenario> {
        let mut s = self.base.clone();
        s.seed = case.seed;
        s.plant.noise = self.noise.clone();
        s.controller.estimate_payload = case.estimate;
        s.name = format!(
            "{}-{}-{}-seed{}{}",
            self.base.name,
            case.kind.name(),
            case.value,
            case.seed,
            if case.estimate { "-estimated" } else { "" }
        );
        match case.kind {
            Kind::Mass => s.plant.payload_mass = Some(case.value),
            Kind::Push => s.pushes.push(Push {
                t0: 6.0,
                t1: 6.2,
                body: Body::Robot2,
                force: [0.0, case.value, 0.0],
            }),
            Kind::Layout => s.obstacles = random_layout(&self.base, case.value as u64 + 1000 * case.seed)?,
        }
        s.validate()?;
        Ok(s)
    }

    /// Runs every case on `jobs` threads; `on_done(done, total)` after each.
    pub fn run(&self, on_done: &(dyn Fn(usize, usize) + Sync)) -> Vec<Outcome> {
        let cases = self.cases();
        let next = AtomicUsize::new(0);
        let done = AtomicUsize::new(0);
        let results = Mutex::new(vec![None; cases.len()]);
        std::thread::scope(|scope| {
            for _ in 0..self.jobs.max(1) {
                scope.spawn(|| loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(case) = cases.get(i) else { break };
                    let outcome = self.outcome(case);
                    results.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(outcome);
                    on_done(done.fetch_add(1, Ordering::Relaxed) + 1, cases.len());
                });
            }
        });
        results
            .into_inner()
            .unwrap_or_else(|e| e.into_inner())
            .into_iter()
            .flatten()
            .collect()
    }

    fn outcome(&self, case: &Case) -> Outcome {
        let result = self.scenario(case).and_then(|s| self.simulate(&s));
        let failed = |error: String| Outcome {
            kind: case.kind,
            value: case.value,
            seed: case.seed,
            estimate: case.estimate,
            success: false,
            reached_goal: false,
            safe: false,
            final_distance_to_goal_m: f64::NAN,
            min_h_m: None,
            longest_h_negative_s: 0.0,
            relaxed_steps: 0,
            solve_ms_median: f64::NAN,
            torque_demand_ratio: None,
            final_mass_estimate_kg: None,
            error: Some(error),
        };
        let (out, torque_demand_ratio) = match result {
            Ok(r) => r,
            Err(e) => return failed(format!("{e:#}")),
        };
        let s = out.summary;
        let safe = match (case.kind, s.min_h_m) {
            (_, None) => true,
            (Kind::Push, Some(h)) => h >= PUSH_H_FLOOR_M && s.longest_h_negative_s < PUSH_H_LONGEST_S,
            (_, Some(h)) => h >= 0.0,
        };
        let torques = torque_demand_ratio.is_none_or(|r| r <= 1.0);
        Outcome {
            kind: case.kind,
            value: case.value,
            seed: case.seed,
            estimate: case.estimate,
            success: s.reached_goal && s.aborted.is_none() && safe && torques,
            reached_goal: s.reached_goal,
            safe,
            final_distance_to_goal_m: s.final_distance_to_goal_m,
            min_h_m: s.min_h_m,
            longest_h_negative_s: s.longest_h_negative_s,
            relaxed_steps: s.relaxed_steps,
            solve_ms_median: s.solve_ms.median,
            torque_demand_ratio,
            final_mass_estimate_kg: s.payload_estimate.map(|e| e.final_mass_kg),
            error: s.aborted,
        }
    }

    /// One case's closed loop on the sweep's plant, and on a full-order plant the largest torque demand
    /// over its limit (beyond the WBC's QP tolerance counts as over: the ratio is then above 1).
    fn simulate(&self, s: &Scenario) -> Result<(RunOutput, Option<f64>)> {
        match self.plant {
            SweepPlant::Srb => Ok((run(s, &ControllerKind::InProcess, &mut |_, _| {})?, None)),
            #[cfg(feature = "mujoco")]
            SweepPlant::Mujoco => {
                use crate::mujoco::plant::{run_mujoco, LoopOptions};
                let out = run_mujoco(s, LoopOptions::default(), &mut |_, _| {})?;
                use tandem_core::wbc::torque_row_slack;
                let desc = s.robot.description();
                let limits: [f64; 12] = core::array::from_fn(|j| desc.joint(j).torque_limit);
                let ratio = out
                    .steps
                    .iter()
                    .filter_map(|st| st.tau_demand)
                    .flat_map(|d| d.into_iter().flatten().zip(limits.iter().cycle()))
                    .map(|(tau, lim)| {
                        if tau > lim + torque_row_slack() {
                            tau / lim
                        } else {
                            (tau / lim).min(1.0)
                        }
                    })
                    .fold(0.0, tandem_core::math::max_or_nan);
                Ok((out, Some(ratio)))
            }
        }
    }
}

/// Draws of a random layout before giving up (a base whose goal no layout can leave safe would otherwise
/// loop forever).
const LAYOUT_ATTEMPTS: usize = 1000;

/// A random layout like exp1's: obstacles on alternate sides of the line, each cutting into a straight
/// path's margin (offset 0.2–0.45 m), 1.1–1.6 m apart along it, and clutter 0.8–1.3 m off the line. Layouts
/// whose goal pose would be unsafe are drawn again, a bounded number of times.
pub fn random_layout(base: &Scenario, seed: u64) -> Result<Vec<Obstacle>> {
    let mut rng = Rng::new(seed ^ 0x5EED_1A70);
    let (a, b) = (base.start.payload_xy, base.goal.payload_xy);
    let len = tandem_mission::scenario::dist(a, b).max(1e-9);
    let d = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
    let at = |s: f64, off: f64| Obstacle {
        xy: [a[0] + s * d[0] - off * d[1], a[1] + s * d[1] + off * d[0]],
        radius: 0.1,
    };
    for _ in 0..LAYOUT_ATTEMPTS {
        let mut obstacles = Vec::new();
        let mut s = rng.range(1.0, 1.3);
        let mut side = if rng.uniform() < 0.5 { 1.0 } else { -1.0 };
        while s < len - 1.2 && obstacles.len() < 4 {
            obstacles.push(at(s, side * rng.range(0.2, 0.45)));
            side = -side;
            s += rng.range(1.1, 1.6);
        }
        while obstacles.len() < 6 {
            let sign = if rng.uniform() < 0.5 { 1.0 } else { -1.0 };
            obstacles.push(at(rng.range(0.5, len), sign * rng.range(0.8, 1.3)));
        }
        let mut candidate = base.clone();
        candidate.obstacles = obstacles;
        if candidate.validate().is_ok() {
            return Ok(candidate.obstacles);
        }
    }
    anyhow::bail!(
        "no valid random layout for {} in {LAYOUT_ATTEMPTS} draws (seed {seed})",
        base.name
    )
}

/// The sweep's headline numbers (`sweep.json`): a part per setting of the payload estimate.
#[derive(Debug, Serialize)]
pub struct SweepSummary {
    pub scenario: String,
    pub plant: SweepPlant,
    pub runs: usize,
    /// The NMPC's normal-force bound per stance foot in every run (N): the base's `controller.fz_max` or
    /// `--fz-max`, `"motors"` resolved for the base's robot.
    pub fz_max_n: f64,
    pub settings: Vec<SettingSummary>,
}

/// The sweep's numbers for one setting of the payload estimate.
#[derive(Debug, Serialize)]
pub struct SettingSummary {
    /// Whether these runs estimated the payload (false: the model fixed at the base's `payload_mass`).
    pub estimate: bool,
    /// Success rate per swept value, per kind.
    pub mass_success: Vec<(f64, f64)>,
    pub push_success: Vec<(f64, f64)>,
    pub layout_success_rate: Option<f64>,
    /// The heaviest true payload every run of which succeeded, with all lighter ones (kg), and its share
    /// of one robot's mass; the paper carried 11.2 kg (74.67 %), its prior work 55 %.
    pub heaviest_payload_kg: Option<f64>,
    pub heaviest_payload_robot_mass_percent: Option<f64>,
    /// The smallest `h` seen in each part of the sweep (m).
    pub min_h_m: PerKind,
}

#[derive(Debug, Serialize)]
pub struct PerKind {
    pub mass: Option<f64>,
    pub push: Option<f64>,
    pub layout: Option<f64>,
}

fn rates(rows: &[&Outcome], kind: Kind, metric: fn(&Outcome) -> bool) -> Vec<(f64, f64)> {
    let mut values: Vec<f64> = rows.iter().filter(|r| r.kind == kind).map(|r| r.value).collect();
    values.sort_by(f64::total_cmp);
    values.dedup();
    values
        .into_iter()
        .map(|v| {
            let of: Vec<&&Outcome> = rows.iter().filter(|r| r.kind == kind && r.value == v).collect();
            (
                v,
                of.iter().filter(|r| metric(r)).count() as f64 / of.len() as f64,
            )
        })
        .collect()
}

/// The settings of the payload estimate among `rows`, in order (fixed first), each with its rows.
fn by_setting(rows: &[Outcome]) -> Vec<(bool, Vec<&Outcome>)> {
    [false, true]
        .into_iter()
        .map(|e| (e, rows.iter().filter(|r| r.estimate == e).collect::<Vec<_>>()))
        .filter(|(_, r)| !r.is_empty())
        .collect()
}

pub fn summarize(base: &Scenario, plant: SweepPlant, robot_mass: f64, rows: &[Outcome]) -> SweepSummary {
    let settings = by_setting(rows)
        .into_iter()
        .map(|(estimate, rows)| {
            let mass_success = rates(&rows, Kind::Mass, |r| r.success);
            let heaviest = mass_success
                .iter()
                .take_while(|(_, rate)| *rate == 1.0)
                .last()
                .map(|(m, _)| *m);
            let layouts: Vec<&&Outcome> = rows.iter().filter(|r| r.kind == Kind::Layout).collect();
            let min_h = |kind: Kind| {
                rows.iter()
                    .filter(|r| r.kind == kind)
                    .filter_map(|r| r.min_h_m)
                    .reduce(f64::min)
            };
            SettingSummary {
                estimate,
                push_success: rates(&rows, Kind::Push, |r| r.success),
                layout_success_rate: (!layouts.is_empty())
                    .then(|| layouts.iter().filter(|r| r.success).count() as f64 / layouts.len() as f64),
                heaviest_payload_kg: heaviest,
                heaviest_payload_robot_mass_percent: heaviest.map(|m| 100.0 * m / robot_mass),
                min_h_m: PerKind {
                    mass: min_h(Kind::Mass),
                    push: min_h(Kind::Push),
                    layout: min_h(Kind::Layout),
                },
                mass_success,
            }
        })
        .collect();
    SweepSummary {
        scenario: base.name.clone(),
        plant,
        runs: rows.len(),
        fz_max_n: base.controller.fz_max.newtons(&base.robot.description()),
        settings,
    }
}

/// Writes `sweep.csv`, `sweep.json` and the success-rate plots into `dir`.
pub fn write_outputs(dir: &Path, summary: &SweepSummary, rows: &[Outcome]) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let csv = dir.join("sweep.csv");
    let mut text = String::from(
        "kind,value,seed,estimate,success,reached_goal,safe,final_distance_to_goal_m,min_h_m,longest_h_negative_s,\
         relaxed_steps,solve_ms_median,torque_demand_ratio,final_mass_estimate_kg,error\n",
    );
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
    for r in rows {
        text += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.kind.name(),
            r.value,
            r.seed,
            r.estimate,
            r.success,
            r.reached_goal,
            r.safe,
            r.final_distance_to_goal_m,
            opt(r.min_h_m),
            r.longest_h_negative_s,
            r.relaxed_steps,
            r.solve_ms_median,
            opt(r.torque_demand_ratio),
            opt(r.final_mass_estimate_kg),
            r.error.as_deref().unwrap_or("").replace([',', '\n'], ";")
        );
    }
    std::fs::write(&csv, text).with_context(|| format!("writing {}", csv.display()))?;
    let json = dir.join("sweep.json");
    std::fs::write(&json, serde_json::to_string_pretty(summary)? + "\n")?;
    let mut written = vec![csv, json];
    let settings = by_setting(rows);
    for (kind, label) in [
        (Kind::Mass, "true payload mass (kg)"),
        (Kind::Push, "push on robot 2 over 0.2 s (N)"),
    ] {
        let mut series = Vec::new();
        for (estimate, rows) in &settings {
            let success = rates(rows, kind, |r| r.success);
            if success.is_empty() {
                continue;
            }
            // With both settings, each curve says which it is.
            let of = match (settings.len(), estimate) {
                (1, _) => "",
                (_, false) => ", fixed model",
                (_, true) => ", estimated",
            };
            series.push((format!("reached goal{of}"), rates(rows, kind, |r| r.reached_goal)));
            series.push((format!("safe{of}"), rates(rows, kind, |r| r.safe)));
            series.push((format!("success{of}"), success));
        }
        if series.is_empty() {
            continue;
        }
        let title = format!("{}: success rate against {}", summary.scenario, kind.name());
        written.extend(crate::plot::write_rate_plot(
            &dir.join(format!("sweep_{}", kind.name())),
            &title,
            label,
            &series,
        )?);
    }
    Ok(written)
}
