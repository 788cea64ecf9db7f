//! The closed loop of `tandem-sim run`: the SRB plant at 1 kHz, the NMPC at 60 Hz warm-started from its last
//! plan, the trot and footholds of the core's planner, the payload reconstructed from the robots; a record
//! per tick and the summary of the run. The NMPC runs in this process or, with
//! [`ControllerKind::Firmware`], with its planner on a board: the firmware under QEMU, or a board on a CAN-FD
//! bus ([`crate::firmware`]).

use crate::firmware::{Board, Firmware, LinkFault, LinkSummary};
use crate::noise::Rng;
use crate::plant::{Grfs, Plant, PlantParams, Pushes, TickReport};
use crate::record::{write_log, ObstacleInfo, PayloadTruth, PushWindow, RunHeader, StepRecord};
use crate::solve::stats;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tandem_core::control::follow::{hold_grfs, stage_grfs};
use tandem_core::control::payload::{PayloadEstimate, PayloadSample};
use tandem_core::control::planner::Planner;
use tandem_core::control::reconstruct::payload_state;
use tandem_core::math::max_or_nan;
use tandem_core::math::vec3::V3;
use tandem_core::model::barrier::h_body;
use tandem_core::model::problem::{Problem, Trajectory};
use tandem_core::model::srb::NX_SRB;
use tandem_core::model::team::{lambda_offset, state_offset, Stance, BODIES, LEGS, NX, PAYLOAD, ROBOTS};
use tandem_core::nmpc::{Nmpc, Outcome, Start};
use tandem_core::wire::link::messages::{RobotMeasurement, Setup as LinkSetup, TeamState};
use tandem_mission::scenario::{dist, pushes_at, Scenario, BODY_NAMES};
use tandem_mission::setup::{Setup, TS};
use tandem_mission::solution::SolveMs;

/// A run reaches its goal when the payload ends this close to it (m). The success criterion of a run,
/// kept apart from the scenario's `goal.tolerance_m` (where the team stops trotting): a team that stops
/// farther away than this has not arrived, and the criterion stays the same across scenarios.
pub const GOAL_TOLERANCE_M: f64 = 0.15;

/// Per-body values in summary files, named as the summary spells them: a field per body of a two-robot
/// team.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PerBody {
    pub robot1: Option<f64>,
    pub robot2: Option<f64>,
    pub payload: Option<f64>,
}
const _: () = assert!(ROBOTS == 2);

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Iterations {
    pub mean: f64,
    pub max: usize,
}

/// `summary.json`. The `solve_ms` and `realtime_factor` fields are wall-clock measurements; every other
/// field is a function of the scenario file alone.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    pub scenario: String,
    pub duration_s: f64,
    pub reached_goal: bool,
    pub final_distance_to_goal_m: f64,
    /// From when the team stood on all feet holding the payload (s): the trot halted at the goal (or was
    /// halted); null when it trotted to the end.
    pub held_at_s: Option<f64>,
    /// Smallest `h` over every body, obstacle and tick (m); null without obstacles.
    pub min_h_m: Option<f64>,
    pub min_h_per_body: PerBody,
    /// Time during which some `h` was negative (s).
    pub time_h_negative_s: f64,
    /// The longest stretch of consecutive ticks with some `h` negative (s).
    pub longest_h_negative_s: f64,
    /// Bodies that started inside a margin (`h < 0`), as `body vs obstacles[i] (h = …)`.
    pub start_inside_margin: Vec<String>,
    /// Largest mount-point mismatch the plant's constraint forces let through in one substep (m).
    pub max_mount_error_m: f64,
    /// RMS of the planar CoM velocity error of all three bodies against their stage-0 references (m/s).
    pub velocity_rmse_mps: f64,
    pub solve_ms: SolveMs,
    pub iterations: Iterations,
    pub status_counts: BTreeMap<String, usize>,
    /// Ticks whose plan relaxed some barrier row.
    pub relaxed_steps: usize,
    /// Ticks on which the solver failed and the previous GRFs were held.
    pub fallback_steps: usize,
    /// Simulated seconds per wall-clock second of the loop.
    pub realtime_factor: f64,
    /// Why the run stopped before its duration (a robot fell, the plant failed); the log and plots cover
    /// the time up to there.
    pub aborted: Option<String>,
    /// With the controller on the firmware: what went over its link.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<LinkSummary>,
    /// With `[controller] estimate_payload`: how the payload estimate ended and how fast it came.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload_estimate: Option<PayloadEstimateSummary>,
}

/// The payload estimate of a run against the plant's true payload.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct PayloadEstimateSummary {
    pub true_mass_kg: f64,
    pub final_mass_kg: f64,
    pub final_com_offset_m: f64,
    /// From the start, when the estimate came within 10 % of the true mass to stay (s); null if it did
    /// not stay there to the end.
    pub time_to_within_10pct_s: Option<f64>,
}

impl PayloadEstimateSummary {
    /// From the log's estimates; `None` without any.
    fn of(steps: &[StepRecord], true_mass_kg: f64) -> Option<Self> {
        let last = steps.last()?.payload_estimate?;
        // Off: farther than 10 % (or not a number).
        let within = |e: PayloadEstimate| (e.mass_kg - true_mass_kg).abs() <= 0.1 * true_mass_kg;
        let off = |s: &StepRecord| s.payload_estimate.is_some_and(|e| !within(e));
        let time_to_within_10pct_s = match steps.iter().rposition(off) {
            None => Some(steps[0].t),
            Some(k) => steps.get(k + 1).map(|s| s.t),
        };
        Some(PayloadEstimateSummary {
            true_mass_kg,
            final_mass_kg: last.mass_kg,
            final_com_offset_m: last.com_offset_m,
            time_to_within_10pct_s,
        })
    }
}

/// Where the NMPC and its planner run.
#[derive(Debug, Default)]
pub enum ControllerKind {
    /// In this process (the default).
    #[default]
    InProcess,
    /// On `board`, over its link with `fault` simulated; its frames logged as CAN-FD frames into `can_log`.
    Firmware {
        board: Board,
        fault: Option<LinkFault>,
        can_log: Option<PathBuf>,
    },
}

/// One tick's plan and what its solve reported.
struct Planned {
    outcome: Outcome,
    iterations: usize,
    relaxed_rows: usize,
    plan: Trajectory,
}

/// The running controller.
enum Controller {
    InProcess { solver: Box<Nmpc>, cold: bool },
    Firmware(Firmware),
}

impl Controller {
    fn start(kind: &ControllerKind, setup: &LinkSetup, seed: u64) -> Result<Controller> {
        Ok(match kind {
            ControllerKind::InProcess => Controller::InProcess {
                solver: Box::new(Nmpc::new(setup.options)),
                cold: true,
            },
            ControllerKind::Firmware {
                board,
                fault,
                can_log,
            } => Controller::Firmware(Firmware::start(board, setup, *fault, seed, can_log.as_deref())?),
        })
    }

    /// The plan of this tick: the host's `problem` solved here, or the firmware's own from the team state
    /// `state` builds (for the link only); `None` when the link lost it.
    fn plan(&mut self, problem: &Problem, state: impl FnOnce() -> TeamState) -> Result<Option<Planned>> {
        match self {
            Controller::InProcess { solver, cold } => {
                let info = solver.solve(problem, if *cold { Start::Cold } else { Start::Shifted });
                *cold = info.status.outcome().failed();
                Ok(Some(Planned {
                    outcome: info.status.outcome(),
                    iterations: info.iterations,
                    relaxed_rows: info.relaxed_rows,
                    plan: solver.trajectory(),
                }))
            }
            Controller::Firmware(fw) => Ok(fw.plan(&state())?.map(|p| Planned {
                outcome: p.outcome,
                iterations: usize::from(p.iterations),
                relaxed_rows: usize::from(p.relaxed_rows),
                plan: p.trajectory(),
            })),
        }
    }

    fn finish(self) -> Result<Option<LinkSummary>> {
        match self {
            Controller::InProcess { .. } => Ok(None),
            Controller::Firmware(fw) => fw.finish().map(Some),
        }
    }
}

/// The link's team state of tick `tick`: the robots' measured states and feet, the payload's where the
/// scenario measures it.
fn team_state(
    tick: u64,
    planner: &Planner,
    x_meas: &[f64; NX],
    feet: &Option<[[Option<V3<f64>>; LEGS]; ROBOTS]>,
    measure_payload: bool,
) -> TeamState {
    let srb = |b: usize| core::array::from_fn(|c| x_meas[state_offset(b) + c]);
    TeamState {
        tick,
        t: tick as f64 * TS,
        phase: planner.gait.cycle_fraction(0, tick),
        robots: core::array::from_fn(|i| RobotMeasurement {
            x: srb(i),
            position_std: 0.0,
            q: [0.0; 12],
            qd: [0.0; 12],
            feet: core::array::from_fn(|l| feet.and_then(|f| f[i][l]).map(Into::into)),
        }),
        payload: measure_payload.then(|| srb(PAYLOAD)),
    }
}

/// One tick of the loop, as a plant carries it out.
pub struct TickContext<'a> {
    pub tick: u64,
    pub problem: &'a Problem,
    pub plan: &'a Trajectory,
    pub planner: &'a Planner,
    /// The GRFs to apply (the plan's first, or the last good ones after a failed solve).
    pub grf: &'a Grfs,
    /// The solve failed: `grf` are the last good GRFs and the plan's later forces are not to be trusted.
    pub failed: bool,
    /// The state the plan started from.
    pub measured: &'a [f64; NX],
}

/// What the closed loop needs of a plant: the true team state and one NMPC tick carried out.
pub trait TeamPlant {
    fn state(&self) -> [f64; NX];
    /// Runs the plant for one tick of `ts` seconds, pushes as a function of time.
    fn advance(&mut self, ts: f64, ctx: &TickContext, push: &dyn Fn(f64) -> Pushes) -> Result<TickReport>;
    /// Measured contact points of the feet (`None` for a foot not measured), where a plant knows better
    /// than the planner where they landed.
    fn feet(&self) -> Option<[[Option<V3<f64>>; LEGS]; ROBOTS]> {
        None
    }
    /// The team's state as the plant's own estimation has it, where the controller is to work on that
    /// instead of the truth with the scenario's sensor noise.
    fn estimate(&self) -> Option<[f64; NX]> {
        None
    }
    /// What a full-order plant measures of its robots over the last tick.
    fn full_order(&self) -> Option<FullOrder> {
        None
    }
}

/// A full-order plant's robots over one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FullOrder {
    /// Trunk (base) height at the tick's end, per robot (m).
    pub trunk_z: [f64; ROBOTS],
    /// The largest |torque| applied to each joint, per robot (N m; within the limits: the motors clip).
    pub tau_max: [[f64; 12]; ROBOTS],
    /// The largest |torque| the controller demanded of each joint before any clip, per robot (N m): for
    /// the MuJoCo plant, at every WBC step, the motor law at the state that step measured with the WBC's
    /// QP torque as the feed-forward (its `τ_ff` before the WBC's safety clip) — the torque the WBC bounds.
    /// Above a limit where the controller asks for more than the motor gives. (Between WBC steps the
    /// drivers' PD works on fresher states; what it applies there, clipped, is `tau_max`.)
    pub tau_demand: [[f64; 12]; ROBOTS],
    /// The smallest margin of any joint to its range's nearer end, per robot (rad,
    /// [`tandem_core::robot::JointSpec::margin`]): the quantity the Go2 runtime faults on.
    pub joint_margin: [f64; ROBOTS],
}

impl TeamPlant for Plant {
    fn state(&self) -> [f64; NX] {
        *Plant::state(self)
    }

    fn advance(&mut self, ts: f64, ctx: &TickContext, push: &dyn Fn(f64) -> Pushes) -> Result<TickReport> {
        Ok(Plant::advance(self, ts, &ctx.problem.stages[0], ctx.grf, push)?)
    }
}

pub struct RunOutput {
    pub header: RunHeader,
    pub steps: Vec<StepRecord>,
    pub summary: Summary,
}

/// Runs `scenario` on the SRB plant with the NMPC where `controller` says; `on_tick(done, total)` after
/// every tick (a progress bar).
pub fn run(
    scenario: &Scenario,
    controller: &ControllerKind,
    on_tick: &mut dyn FnMut(u64, u64),
) -> Result<RunOutput> {
    let setup = Setup::new(scenario)?;
    let truth = setup.truth()?;
    let mut plant = Plant::new(
        PlantParams {
            team: truth,
            friction: setup.model.friction,
            dt: scenario.plant.dt.unwrap_or(1e-3),
            grf_delay_s: scenario.plant.grf_delay_s,
            grf_lag_s: scenario.plant.grf_lag_s,
        },
        setup.start_pose(&truth),
    )
    .context("setting up the plant")?;
    run_on(&setup, &mut plant, controller, on_tick)
}

/// Runs the scenario of `setup` in closed loop on `plant`. A tick whose plan the firmware's link lost
/// follows the last plan at the stage of the moment, as `tandem-go2`'s robot loops follow a late plan;
/// past that plan's horizon there is nothing left to follow and the run stops (a robot would damp).
pub fn run_on(
    setup: &Setup,
    plant: &mut dyn TeamPlant,
    controller: &ControllerKind,
    on_tick: &mut dyn FnMut(u64, u64),
) -> Result<RunOutput> {
    let scenario = setup.scenario;
    // `h` as the scenario defines safety (the NMPC's rows may carry a margin on top).
    let safety = setup.safety();
    let start_inside_margin = check_start(scenario, &plant.state())?;
    let mut planner = setup.planner();
    let mut controller = Controller::start(
        controller,
        &LinkSetup {
            planner: planner.clone(),
            options: setup.options(),
        },
        scenario.seed,
    )?;
    let mut rng = Rng::new(scenario.seed);
    let push = |t: f64| pushes_at(&scenario.pushes, t);
    let mut payload = setup.payload_estimator()?;
    // What the estimate is measured against, in the header (the figure) and the summary.
    let truth = payload.as_ref().map(|_| payload_truth(setup)).transpose()?;
    if payload.is_some() && !matches!(controller, Controller::InProcess { .. }) {
        bail!(
            "`controller.estimate_payload` needs the NMPC in this process: the firmware's planner keeps the \
             model it was set up with"
        );
    }
    // The last tick's measured state, the mean GRFs the plant applied over it and its stance: the
    // payload estimator's sample interval ends at this tick's measurement.
    let mut last_tick: Option<([f64; NX], Grfs, Stance)> = None;

    let ticks = (scenario.duration_s / TS).round() as u64;
    let mut steps = Vec::with_capacity(ticks as usize);
    let mut grf_cmd = [[V3::zeros(); LEGS]; ROBOTS];
    // The last plan and its tick, for the ticks without one; how many such ticks in a row.
    let mut last: Option<(u64, Trajectory)> = None;
    let mut without = 0;
    let mut aborted = None;
    let wall = Instant::now();
    for tick in 0..ticks {
        let x = plant.state();
        let x_meas = plant
            .estimate()
            .unwrap_or_else(|| measure(scenario, &setup.model.team, &x, &mut rng));
        if let (Some(est), Some((before, grf, stance))) = (payload.as_mut(), &last_tick) {
            est.update(&PayloadSample {
                dt: TS,
                before,
                after: &x_meas,
                grf,
                stance,
            });
            est.apply(&mut planner.model);
        }
        let feet = plant.feet();
        if let Some(feet) = feet {
            for i in 0..ROBOTS {
                for (l, foot) in feet[i].iter().enumerate() {
                    if let Some(foot) = foot {
                        planner.correct_stance_foot(tick, i, l, *foot);
                    }
                }
            }
        }
        let problem = planner.problem(tick, &x_meas);
        let state = || team_state(tick, &planner, &x_meas, &feet, scenario.measure_payload);
        let t0 = Instant::now();
        let planned = controller.plan(&problem, state)?;
        let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t = tick as f64 * TS;
        let (plan, failed, status, iterations, relaxed_rows) = match planned {
            Some(p) => {
                // A failed solve leaves no plan to trust: hold the last GRFs (the next solve starts afresh).
                let failed = hold_grfs(p.outcome, &p.plan, &mut grf_cmd);
                without = 0;
                last = Some((tick, p.plan.clone()));
                (p.plan, failed, p.outcome.as_str(), p.iterations, p.relaxed_rows)
            }
            None => {
                without += 1;
                // The last plan's stage of the moment, while the plan has one.
                let held = last.as_ref().and_then(|(since, plan)| {
                    Some((plan, stage_grfs(plan, usize::try_from(tick - since).ok()?)?))
                });
                let Some((plan, grfs)) = held else {
                    aborted = Some(format!(
                        "stopped at t = {t:.3} s: no plan from the firmware for {without} ticks, none left to \
                         follow (the team would damp)"
                    ));
                    break;
                };
                grf_cmd = grfs;
                (plan.clone(), true, "no_plan", 0, 0)
            }
        };
        let ctx = TickContext {
            tick,
            problem: &problem,
            plan: &plan,
            planner: &planner,
            grf: &grf_cmd,
            failed,
            measured: &x_meas,
        };
        let report = match plant.advance(TS, &ctx, &|s| push(s)) {
            Ok(r) => r,
            Err(e) => {
                aborted = Some(format!("plant failed at t = {t:.3} s: {e:#}"));
                break;
            }
        };
        last_tick = Some((x_meas, report.grf_applied, problem.stages[0]));
        let full_order = plant.full_order();
        steps.push(StepRecord {
            t,
            x: bodies(&x),
            x_meas: bodies(&x_meas),
            x_ref: bodies(&problem.xref[0]),
            plan_p: plan
                .x
                .iter()
                .map(|xk| core::array::from_fn(|b| core::array::from_fn(|c| xk[state_offset(b) + c])))
                .collect(),
            grf: report.grf_applied.map(|robot| robot.map(Into::into)),
            contact: problem.stages[0].contact,
            lambda: core::array::from_fn(|i| core::array::from_fn(|c| plan.u[0][lambda_offset(i) + c])),
            lambda_plant: report.lambda,
            h: scenario
                .obstacles
                .iter()
                .map(|o| core::array::from_fn(|b| h_body(&safety, &x, b, o.xy)))
                .collect(),
            solve_ms,
            iterations,
            status: status.to_string(),
            relaxed_rows,
            mount_error: report.mount_error,
            trunk_z: full_order.map(|f| f.trunk_z),
            tau_max: full_order.map(|f| f.tau_max),
            tau_demand: full_order.map(|f| f.tau_demand),
            joint_margin: full_order.map(|f| f.joint_margin),
            payload_estimate: payload.as_ref().map(|e| e.estimate()),
        });
        on_tick(tick + 1, ticks);
        if let Some(why) = fallen(&plant.state(), setup.stand_height) {
            aborted = Some(format!("stopped at t = {:.3} s: {why}", t + TS));
            break;
        }
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let link = controller.finish()?;
    let header = RunHeader {
        scenario: scenario.name.clone(),
        ts: TS,
        d_thr: scenario.d_thr,
        obstacles: scenario
            .obstacles
            .iter()
            .map(|o| ObstacleInfo {
                xy: o.xy,
                radius: o.radius,
            })
            .collect(),
        start_xy: scenario.start.payload_xy,
        goal_xy: scenario.goal.payload_xy,
        pushes: scenario
            .pushes
            .iter()
            .map(|p| PushWindow {
                t0: p.t0,
                t1: p.t1,
                body: BODY_NAMES[p.body.index()].to_string(),
                force: p.force,
            })
            .collect(),
        payload_truth: truth,
    };
    let o = state_offset(PAYLOAD);
    let end = plant.state();
    let final_distance = dist([end[o], end[o + 1]], scenario.goal.payload_xy);
    let held_at = planner
        .holding_since()
        .filter(|&h| h < steps.len() as u64)
        .map(|h| h as f64 * TS);
    let mut summary = summarize(
        scenario,
        &steps,
        final_distance,
        held_at,
        start_inside_margin,
        wall_s,
    );
    if aborted.is_some() {
        summary.reached_goal = false;
        summary.aborted = aborted;
    }
    summary.payload_estimate = truth.and_then(|t| PayloadEstimateSummary::of(&steps, t.mass_kg));
    summary.link = link.map(|mut l| {
        l.ticks_without_plan = steps.iter().filter(|s| s.status == "no_plan").count() as u64;
        l.longest_without_plan = longest_run(steps.iter().map(|s| s.status == "no_plan"));
        l
    });
    Ok(RunOutput {
        header,
        steps,
        summary,
    })
}

/// The plant's payload as the estimator sees it: its mass, and its centre along the bar from the model's
/// (mounts at the model's less that offset, averaged over the mounts).
fn payload_truth(setup: &Setup) -> Result<PayloadTruth> {
    let truth = setup.truth()?;
    let model = &setup.model.team.payload_mounts;
    let offset = (0..ROBOTS)
        .map(|i| model[i][0] - truth.payload_mounts[i][0])
        .sum::<f64>()
        / ROBOTS as f64;
    Ok(PayloadTruth {
        mass_kg: truth.payload.mass,
        com_offset_m: offset,
    })
}

/// The longest run of `true` in `flags`.
fn longest_run(flags: impl Iterator<Item = bool>) -> u64 {
    flags
        .fold((0, 0), |(longest, run), f| {
            let run = if f { run + 1 } else { 0 };
            (longest.max(run), run)
        })
        .0
}

/// Refuses a start with a body inside an obstacle; names the bodies that start inside a margin.
fn check_start(scenario: &Scenario, x: &[f64; NX]) -> Result<Vec<String>> {
    let mut inside_margin = Vec::new();
    for (i, o) in scenario.obstacles.iter().enumerate() {
        for (b, name) in BODY_NAMES.iter().enumerate() {
            let p = [x[state_offset(b)], x[state_offset(b) + 1]];
            let d = dist(p, o.xy);
            if d < o.radius {
                bail!(
                    "start: {name} would stand {d:.3} m from the centre of obstacles[{i}], inside the obstacle \
                     itself (radius {} m); move `start.payload_xy` or the obstacle",
                    o.radius
                );
            }
            if d < scenario.d_thr {
                inside_margin.push(format!(
                    "{name} vs obstacles[{i}] (h = {:.3} m)",
                    d - scenario.d_thr
                ));
            }
        }
    }
    Ok(inside_margin)
}

/// Whether a robot has fallen: its CoM below half the standing height, or tilted past 60°. The SRB plant
/// has no ground under the trunk, so a team that cannot carry its load would otherwise sink on forever.
fn fallen(x: &[f64; NX], stand_height: f64) -> Option<String> {
    (0..ROBOTS).find_map(|i| {
        let o = state_offset(i);
        let (z, roll, pitch) = (x[o + 2], x[o + 3], x[o + 4]);
        let tilt = (roll.cos() * pitch.cos()).clamp(-1.0, 1.0).acos();
        let name = BODY_NAMES[i];
        if !(z.is_finite() && tilt.is_finite()) {
            Some(format!("{name}'s state is not finite"))
        } else if z < 0.5 * stand_height {
            Some(format!(
                "{name} fell: CoM at {z:.3} m, below half its standing height"
            ))
        } else if tilt > 60f64.to_radians() {
            Some(format!("{name} fell: tilted {:.0}°", tilt.to_degrees()))
        } else {
            None
        }
    })
}

/// What the NMPC is handed: the robots' states with the scenario's noise, and the payload's reconstructed
/// from them (or measured, with the same noise, where the scenario says so).
fn measure(
    scenario: &Scenario,
    team: &tandem_core::model::team::TeamParams,
    x: &[f64; NX],
    rng: &mut Rng,
) -> [f64; NX] {
    let n = &scenario.plant.noise;
    let sigma = [n.position_m, n.angle_rad, n.velocity_mps, n.rate_radps];
    let mut m = *x;
    let noisy = if scenario.measure_payload { BODIES } else { ROBOTS };
    for b in 0..noisy {
        for (block, s) in sigma.iter().enumerate() {
            if *s > 0.0 {
                for c in 0..3 {
                    m[state_offset(b) + 3 * block + c] += s * rng.normal();
                }
            }
        }
    }
    if !scenario.measure_payload {
        payload_state(team, &mut m);
    }
    m
}

fn bodies(x: &[f64; NX]) -> [[f64; NX_SRB]; BODIES] {
    core::array::from_fn(|b| core::array::from_fn(|c| x[state_offset(b) + c]))
}

fn summarize(
    scenario: &Scenario,
    steps: &[StepRecord],
    final_distance: f64,
    held_at_s: Option<f64>,
    start_inside_margin: Vec<String>,
    wall_s: f64,
) -> Summary {
    let mut min_body = [None::<f64>; BODIES];
    let mut negative_ticks = 0;
    let mut stretch = 0;
    let mut longest = 0;
    let mut vel_sq = 0.0;
    let mut status_counts = BTreeMap::new();
    for s in steps {
        for row in &s.h {
            for (b, h) in row.iter().enumerate() {
                min_body[b] = Some(min_body[b].map_or(*h, |m: f64| m.min(*h)));
            }
        }
        let negative = s.h.iter().flatten().any(|h| *h < 0.0);
        negative_ticks += usize::from(negative);
        stretch = if negative { stretch + 1 } else { 0 };
        longest = longest.max(stretch);
        for b in 0..BODIES {
            for c in 6..8 {
                vel_sq += (s.x[b][c] - s.x_ref[b][c]).powi(2);
            }
        }
        *status_counts.entry(s.status.clone()).or_insert(0) += 1;
    }
    let n = steps.len().max(1) as f64;
    let mut times: Vec<f64> = steps.iter().map(|s| s.solve_ms).collect();
    let min_h = min_body.iter().flatten().copied().reduce(f64::min);
    Summary {
        scenario: scenario.name.clone(),
        duration_s: steps.len() as f64 * TS,
        reached_goal: final_distance <= GOAL_TOLERANCE_M,
        final_distance_to_goal_m: final_distance,
        held_at_s,
        min_h_m: min_h,
        min_h_per_body: PerBody {
            robot1: min_body[0],
            robot2: min_body[1],
            payload: min_body[PAYLOAD],
        },
        time_h_negative_s: negative_ticks as f64 * TS,
        longest_h_negative_s: longest as f64 * TS,
        start_inside_margin,
        max_mount_error_m: steps.iter().map(|s| s.mount_error).fold(0.0, max_or_nan),
        velocity_rmse_mps: (vel_sq / (BODIES as f64 * n)).sqrt(),
        solve_ms: stats(&mut times),
        iterations: Iterations {
            mean: steps.iter().map(|s| s.iterations as f64).sum::<f64>() / n,
            max: steps.iter().map(|s| s.iterations).max().unwrap_or(0),
        },
        status_counts,
        relaxed_steps: steps.iter().filter(|s| s.relaxed_rows > 0).count(),
        fallback_steps: steps
            .iter()
            .filter(|s| matches!(s.status.as_str(), "numerical_failure" | "invalid_input"))
            .count(),
        realtime_factor: steps.len() as f64 * TS / wall_s.max(1e-9),
        aborted: None,
        link: None,
        payload_estimate: None,
    }
}

/// What a run prints at its end, a few lines for a person: whether the team arrived and from when it stood
/// holding the payload, its closest approach to an obstacle, the solver's time and iterations, the ticks it
/// failed. The full record is `summary.json`.
pub fn report(out: &RunOutput) -> String {
    let s = &out.summary;
    let mut lines = vec![if s.reached_goal {
        format!(
            "{}: reached the goal: payload {:.3} m from it after {:.2} s",
            s.scenario, s.final_distance_to_goal_m, s.duration_s
        )
    } else {
        format!(
            "{}: did not reach the goal: payload {:.3} m from it after {:.2} s (tolerance {GOAL_TOLERANCE_M} m)",
            s.scenario, s.final_distance_to_goal_m, s.duration_s
        )
    }];
    lines.push(match s.held_at_s {
        Some(t) => format!("held on all feet from t = {t:.2} s"),
        None => "never held: trotted to the end".to_string(),
    });
    if let Some(why) = &s.aborted {
        lines.push(format!("aborted: {why}"));
    }
    lines.push(match closest(&out.steps) {
        Some(c) => format!(
            "min h {:.4} m: {} vs obstacles[{}] at t = {:.2} s; h < 0 for {:.3} s",
            c.h, BODY_NAMES[c.body], c.obstacle, c.t, s.time_h_negative_s
        ),
        None => "min h: no obstacles".to_string(),
    });
    if !s.start_inside_margin.is_empty() {
        lines.push(format!(
            "started inside a margin: {}",
            s.start_inside_margin.join(", ")
        ));
    }
    lines.push(format!(
        "solve {:.2} ms median, {:.2} ms p99 ({:.2}x real time); iterations {:.1} mean, {} max",
        s.solve_ms.median, s.solve_ms.p99, s.realtime_factor, s.iterations.mean, s.iterations.max
    ));
    if s.fallback_steps > 0 {
        lines.push(format!(
            "fallbacks: {} held the previous GRFs after a failed solve",
            ticks(s.fallback_steps)
        ));
    }
    if s.relaxed_steps > 0 {
        lines.push(format!("{} relaxed a barrier row", ticks(s.relaxed_steps)));
    }
    lines.join("\n")
}

/// "1 tick", "2 ticks".
fn ticks(n: usize) -> String {
    format!("{n} tick{}", if n == 1 { "" } else { "s" })
}

/// The smallest `h` of a run and where it happened.
struct Closest {
    h: f64,
    t: f64,
    obstacle: usize,
    body: usize,
}

fn closest(steps: &[StepRecord]) -> Option<Closest> {
    let mut best: Option<Closest> = None;
    for s in steps {
        for (obstacle, row) in s.h.iter().enumerate() {
            for (body, &h) in row.iter().enumerate() {
                if best.as_ref().is_none_or(|b| h < b.h) {
                    best = Some(Closest {
                        h,
                        t: s.t,
                        obstacle,
                        body,
                    });
                }
            }
        }
    }
    best
}

/// The run as an MCAP file for Foxglove: the header on `/tandem/scenario`, every tick's record (states,
/// plan, GRFs, wrenches, `h`, solver) on `/tandem/step` at its simulated time, the summary on
/// `/tandem/summary` at the end.
fn write_mcap(path: &Path, out: &RunOutput) -> Result<()> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut w = tandem_mission::mcap::McapWriter::new(file)?;
    let object = r#"{"type": "object"}"#;
    let scenario = w.channel("/tandem/scenario", "tandem.RunHeader", object)?;
    let step = w.channel("/tandem/step", "tandem.StepRecord", object)?;
    let summary = w.channel("/tandem/summary", "tandem.Summary", object)?;
    let ns = |t: f64| (t.max(0.0) * 1e9).round() as u64;
    w.message(scenario, 0, &serde_json::to_vec(&out.header)?)?;
    for s in &out.steps {
        w.message(step, ns(s.t), &serde_json::to_vec(s)?)?;
    }
    w.message(
        summary,
        ns(out.summary.duration_s),
        &serde_json::to_vec(&out.summary)?,
    )?;
    w.finish()?;
    Ok(())
}

/// Writes a run's `summary.json`, `steps.jsonl`, `run.mcap` and (unless `plots` is false) its plots into `dir`; returns
/// the paths written.
pub fn write_outputs(dir: &Path, out: &RunOutput, plots: bool) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let summary = dir.join("summary.json");
    std::fs::write(&summary, serde_json::to_string_pretty(&out.summary)? + "\n")
        .with_context(|| format!("writing {}", summary.display()))?;
    let log = dir.join("steps.jsonl");
    write_log(&log, &out.header, &out.steps)?;
    let mcap = dir.join("run.mcap");
    write_mcap(&mcap, out).with_context(|| format!("writing {}", mcap.display()))?;
    let mut written = vec![summary, log, mcap];
    if plots {
        written.extend(crate::plot::write_run_plots(dir, &out.header, &out.steps)?);
    }
    Ok(written)
}
