//! The whole controller on the MCU: exp1's team (two Go2s, the 5 kg payload, its six obstacles) planned,
//! solved by the NMPC and followed by both robots' whole-body controllers, tick by tick.
//!
//! The plant is the NMPC's own prediction: each tick starts from the previous plan's stage 1, so the run
//! needs no simulator on the board and is the same sequence of solves wherever it runs. Each robot's WBC
//! takes one step per tick at the plan's first stage, from its home configuration carried to the robot's
//! planned place (at rest): the QP the robot would solve, sized and conditioned as in the loop.
//!
//! The firmware counts instructions around [`Meter`]'s sections; the host runs the same code with a meter
//! that counts nothing and checks the reports agree number by number.

use core::fmt::{self, Write};

use tandem_core::control::follow::{hold_grfs, PlanFollower, RobotPlan};
use tandem_core::control::gait::{Footholds, Trot};
use tandem_core::control::planner::{nominal_feet, stand_height, team_pose, Line, Planner};
use tandem_core::dynamics::{NQ, NV};
use tandem_core::math::gemm::Simd;
use tandem_core::math::vec3::V3;
use tandem_core::model::friction::FrictionParams;
use tandem_core::model::problem::ModelParams;
use tandem_core::model::srb::SrbParams;
use tandem_core::model::team::{state_offset, Integrator, TeamParams, LEGS, NX, ROBOTS};
use tandem_core::nmpc::{Mode, Nmpc, Options, Start, Status};
use tandem_core::robot::{RobotDescription, NUM_JOINTS};
use tandem_core::wbc::{home_configuration, Wbc, WbcGains};

/// NMPC sample time (s): 60 Hz.
pub const TS: f64 = 1.0 / 60.0;
/// WBC period (s): 500 Hz.
pub const WBC_DT: f64 = 0.002;
/// Ticks the firmware runs in each pass: the half-second stand (30 ticks) and the first trot steps.
pub const TICKS: u64 = 36;
/// The passes the firmware runs and measures, each from exp1's start: the closed-loop modes of the NMPC —
/// converged solves (exp1's), and the real-time iteration, one predictor–corrector step a tick after a
/// converged first tick (the scenario key `[controller] mode = "rti"`).
pub const PASSES: [(&str, Mode); 2] = [
    ("converged", Mode::Converged),
    ("rti", Mode::RealTimeIteration { steps: 1 }),
];

/// exp1 (`host-sim/scenarios/exp1.toml` with the scenario defaults it leaves unset), the numbers the
/// firmware has no file to read them from; a host test checks them against the scenario's setup.
pub mod exp1 {
    pub const PAYLOAD_MASS: f64 = 5.0;
    /// The 5 kg payload's principal inertia, scaled with the mass as a scenario without
    /// `payload_inertia` scales it.
    pub const PAYLOAD_INERTIA_5KG: [f64; 3] = [0.0542, 0.2833, 0.3042];
    pub const PAYLOAD_MOUNTS: [[f64; 3]; 2] = [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]];
    pub const ROBOT_MOUNT: [f64; 3] = [0.0, 0.0, 0.1];
    /// `d_thr` and the NMPC's margin on it (m).
    pub const D_THR: f64 = 0.5;
    pub const MARGIN: f64 = 0.01;
    pub const MU: f64 = 0.6;
    pub const FZ_MAX: f64 = 150.0;
    pub const START: [f64; 2] = [0.0, 0.0];
    pub const GOAL: [f64; 2] = [5.0, 0.0];
    pub const V_DES: f64 = 0.3;
    pub const LEAD: f64 = 0.25;
    pub const GOAL_TOLERANCE: f64 = 0.05;
    pub const PERIOD: f64 = 0.4;
    pub const STAND: f64 = 0.5;
    pub const RAIBERT_GAIN: f64 = 0.03;
    pub const REACH: f64 = 0.12;
    pub const SWING_HEIGHT: f64 = 0.08;
    pub const MAX_ITER: usize = 10;
    pub const TOL: f64 = 1e-8;
    pub const OBSTACLES: [[f64; 2]; 6] = [
        [1.1, 0.38],
        [2.4, -0.36],
        [3.6, 0.36],
        [1.7, 1.05],
        [3.0, -1.05],
        [4.6, -0.95],
    ];
}

/// Why the controller could not be set up or could not step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SetupError {
    /// The robot description's or the payload's rigid body is invalid.
    Body,
    /// A WBC refused its model or its targets.
    Wbc,
}

/// The NMPC's options in closed-loop mode `mode`: exp1's cap and tolerance, the portable dense products
/// (the same arithmetic on the MCU and on any host).
pub fn options(mode: Mode) -> Options {
    Options {
        max_iter: exp1::MAX_ITER,
        mode,
        tol: exp1::TOL,
        simd: Simd::Portable,
        ..Options::default()
    }
}

/// exp1's planner on the Go2 description.
pub fn planner() -> Result<Planner, SetupError> {
    let desc = RobotDescription::go2();
    let srb = desc.srb().map_err(|_| SetupError::Body)?;
    let team = TeamParams {
        robot: srb.params,
        robot_mount: V3::from(exp1::ROBOT_MOUNT),
        payload: SrbParams::diagonal(
            exp1::PAYLOAD_MASS,
            exp1::PAYLOAD_INERTIA_5KG.map(|v| v * exp1::PAYLOAD_MASS / 5.0),
        )
        .map_err(|_| SetupError::Body)?,
        payload_mounts: exp1::PAYLOAD_MOUNTS.map(V3::from),
        gravity: 9.81,
        ts: TS,
        integrator: Integrator::Euler,
    };
    let mut model = ModelParams::paper(team, exp1::D_THR + exp1::MARGIN);
    model.friction = FrictionParams {
        mu: exp1::MU,
        fz_max: exp1::FZ_MAX,
    };
    Ok(Planner::new(
        model,
        Trot::from_seconds(exp1::PERIOD, exp1::STAND, TS),
        Footholds {
            nominal: nominal_feet(&desc, &srb),
            gain: exp1::RAIBERT_GAIN,
            reach: exp1::REACH,
        },
        Line {
            start: exp1::START,
            goal: exp1::GOAL,
            v_des: exp1::V_DES,
            lead: exp1::LEAD,
            robot_height: stand_height(&desc, &srb),
            goal_tolerance: exp1::GOAL_TOLERANCE,
        },
        exp1::OBSTACLES.iter().copied().collect(),
    ))
}

/// The part of the work a [`Meter`] is asked to count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Section {
    /// One NMPC solve (cold on the first tick, warm from the shifted plan after it).
    Solve,
    /// One robot's WBC step.
    WbcStep,
}

/// Counts the work of a [`Section`] between `begin` and `end` (instructions on the firmware).
pub trait Meter {
    fn begin(&mut self);
    fn end(&mut self, section: Section, tick: u64);
}

/// A meter that counts nothing (the host's).
pub struct NoMeter;

impl Meter for NoMeter {
    fn begin(&mut self) {}
    fn end(&mut self, _: Section, _: u64) {}
}

/// What a tick computed: the NMPC's verdict and plan, and each robot's joint commands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickReport {
    pub status: Status,
    pub iterations: usize,
    pub cost: f64,
    /// The plan's stage 1: the next tick's state.
    pub x_next: [f64; NX],
    /// Feed-forward torque and position target per robot and motor.
    pub tau_ff: [[f64; NUM_JOINTS]; ROBOTS],
    pub q_des: [[f64; NUM_JOINTS]; ROBOTS],
}

/// The controller's state between ticks; the NMPC and the WBCs live where the caller keeps them (on the
/// MCU in statics: 651 KB together).
pub struct Controller {
    planner: Planner,
    desc: RobotDescription,
    follower: [PlanFollower; ROBOTS],
    grf: [[V3<f64>; LEGS]; ROBOTS],
    cold: bool,
    x: [f64; NX],
    tick: u64,
}

impl Controller {
    /// exp1 at its start: the team level and at rest over the start point.
    pub fn exp1() -> Result<Controller, SetupError> {
        let planner = planner()?;
        let desc = RobotDescription::go2();
        let x = team_pose(
            &planner.model.team,
            exp1::START,
            0.0,
            planner.line.robot_height,
            [0.0; 2],
        );
        Ok(Controller {
            planner,
            desc,
            follower: [PlanFollower::new(desc.foot_radius, exp1::SWING_HEIGHT); ROBOTS],
            grf: [[V3::zeros(); LEGS]; ROBOTS],
            cold: true,
            x,
            tick: 0,
        })
    }

    /// A WBC for each robot of this controller's team.
    pub fn wbc(&self) -> Result<Wbc, SetupError> {
        let m = &self.planner.model;
        Wbc::carrying(
            &self.desc,
            m.team.gravity,
            m.friction,
            m.team.robot_mount,
            WbcGains::default(),
            WBC_DT,
        )
        .map_err(|_| SetupError::Wbc)
    }

    /// Robot `i`'s home configuration with its base where the SRB state `x` puts the robot, at rest.
    fn configuration(&self, x: &[f64; NX], i: usize) -> [f64; NQ] {
        let o = state_offset(i);
        let mut q = home_configuration(&self.desc);
        let half = 0.5 * x[o + 5];
        q[0] = x[o];
        q[1] = x[o + 1];
        q[3..7].copy_from_slice(&[0.0, 0.0, libm::sin(half), libm::cos(half)]);
        q
    }

    /// One tick: the problem from the current state, the NMPC's solve, each robot's WBC step on its share
    /// of the plan, and the plant's step to the plan's stage 1.
    pub fn tick(
        &mut self,
        nmpc: &mut Nmpc,
        wbc: &mut [Wbc; ROBOTS],
        meter: &mut impl Meter,
    ) -> Result<TickReport, SetupError> {
        let tick = self.tick;
        let problem = self.planner.problem(tick, &self.x);
        meter.begin();
        let info = nmpc.solve(&problem, if self.cold { Start::Cold } else { Start::Shifted });
        meter.end(Section::Solve, tick);
        let plan = nmpc.trajectory();
        self.cold = hold_grfs(info.status.outcome(), &plan, &mut self.grf);
        let t0 = tick as f64 * TS;
        let mut tau_ff = [[0.0; NUM_JOINTS]; ROBOTS];
        let mut q_des = [[0.0; NUM_JOINTS]; ROBOTS];
        for i in 0..ROBOTS {
            let share = RobotPlan::from_nmpc(
                i,
                tick,
                t0,
                &problem,
                &plan,
                &self.planner,
                &self.x,
                (&self.grf[i], self.cold),
            );
            let q = self.configuration(&plan.x[0], i);
            let feet = wbc[i]
                .hold_targets(&q, [true; LEGS], 0.0)
                .map_err(|_| SetupError::Wbc)?
                .foot;
            let targets = self.follower[i].targets(&share, t0, &feet);
            meter.begin();
            let (cmd, _) = wbc[i]
                .step(&q, &[0.0; NV], &targets)
                .map_err(|_| SetupError::Wbc)?;
            meter.end(Section::WbcStep, tick);
            for (j, c) in cmd.iter().enumerate() {
                tau_ff[i][j] = c.tau_ff;
                q_des[i][j] = c.q_des;
            }
        }
        self.x = plan.x[1];
        self.tick += 1;
        Ok(TickReport {
            status: info.status,
            iterations: info.iterations,
            cost: info.cost,
            x_next: self.x,
            tau_ff,
            q_des,
        })
    }
}

/// The report of a tick of pass `pass` in the smoke report's `label = value` form (labels
/// `PASS.tick[k].…`), the status as a comment.
pub fn write_tick(w: &mut impl Write, pass: &str, tick: u64, r: &TickReport) -> fmt::Result {
    writeln!(w, "# {pass} tick {tick}: {}", r.status.as_str())?;
    writeln!(w, "{pass}.tick[{tick}].iterations = {:e}", r.iterations as f64)?;
    writeln!(w, "{pass}.tick[{tick}].cost = {:e}", r.cost)?;
    for (k, v) in r.x_next.iter().enumerate() {
        writeln!(w, "{pass}.tick[{tick}].x_next[{k}] = {v:e}")?;
    }
    for i in 0..ROBOTS {
        for j in 0..NUM_JOINTS {
            writeln!(w, "{pass}.tick[{tick}].tau_ff[{i}][{j}] = {:e}", r.tau_ff[i][j])?;
            writeln!(w, "{pass}.tick[{tick}].q_des[{i}][{j}] = {:e}", r.q_des[i][j])?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stand and the first trot steps solve (cold, then warm and converged or at the cap), the plan
    /// keeps the team near its start, and every command is finite.
    #[test]
    fn the_controller_runs_the_stand_and_the_first_steps() {
        let mut c = Controller::exp1().unwrap();
        let mut nmpc = Box::new(Nmpc::new(options(Mode::Converged)));
        let mut wbc = Box::new([c.wbc().unwrap(), c.wbc().unwrap()]);
        let mut reports = Vec::new();
        for _ in 0..TICKS {
            reports.push(c.tick(&mut nmpc, &mut wbc, &mut NoMeter).unwrap());
        }
        assert!(reports
            .iter()
            .all(|r| matches!(r.status, Status::Converged | Status::MaxIterations)));
        assert!(reports.iter().filter(|r| r.status == Status::Converged).count() >= 30);
        let last = reports.last().unwrap();
        let o = state_offset(2);
        assert!(
            last.x_next[o].abs() < 0.1 && last.x_next[o + 1].abs() < 0.05,
            "{:?}",
            &last.x_next[o..o + 3]
        );
        assert!(reports.iter().all(|r| r
            .tau_ff
            .iter()
            .chain(r.q_des.iter())
            .flatten()
            .all(|v| v.is_finite())));
    }
}
