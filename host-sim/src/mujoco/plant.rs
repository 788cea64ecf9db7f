//! The full-order plant of the closed loop: MuJoCo at 1 kHz, one whole-body controller per robot at 500 Hz
//! turning each NMPC tick's plan into Go2 motor commands (`τ = τ_ff + kp (q_des − q) + kd (q̇_des − q̇)`,
//! evaluated at every MuJoCo step as the motor drivers do, clipped to the torque limits). What the
//! controller demanded — the motor law at the state each WBC step measured, before any clip — is recorded
//! next to what was applied ([`FullOrder::tau_demand`]).
//!
//! Per WBC step the targets come from the robot's share of the tick's plan through
//! [`tandem_core::control::follow`], as in the Linux runtime.

use super::estimation::Estimation;
use super::sim::TeamSim;
use super::SceneParams;
use crate::plant::{Pushes, TickReport};
use crate::run::{run_on, ControllerKind, FullOrder, RunOutput, TeamPlant, TickContext};
use anyhow::Result;
use tandem_core::control::follow::{PlanFollower, RobotPlan};
use tandem_core::dynamics::{NQ, NV};
use tandem_core::math::max_or_nan;
use tandem_core::math::vec3::{self, V3};
use tandem_core::model::friction::FrictionParams;
use tandem_core::model::team::{NX, PAYLOAD, ROBOTS};
use tandem_core::robot::{RobotDescription, NUM_JOINTS};
use tandem_core::wbc::{JointCommand, Wbc, WbcGains};
use tandem_mission::scenario::Scenario;
use tandem_mission::setup::Setup;

/// WBC period (s): 500 Hz.
pub const WBC_DT: f64 = 0.002;

pub struct MujocoPlant {
    sim: TeamSim,
    wbc: [Box<Wbc>; ROBOTS],
    desc: RobotDescription,
    follower: [PlanFollower; ROBOTS],
    commands: [[JointCommand; NUM_JOINTS]; ROBOTS],
    next_wbc: f64,
    trunk_z: [f64; ROBOTS],
    tau_max: [[f64; NUM_JOINTS]; ROBOTS],
    tau_demand: [[f64; NUM_JOINTS]; ROBOTS],
    joint_margin: [f64; ROBOTS],
    observer: Option<StepObserver>,
    /// How long after its tick's measurement a plan takes effect (s), and the plans followed until then.
    plan_delay: f64,
    previous: Option<[RobotPlan; ROBOTS]>,
    /// The runtime's estimation, when the controllers are to work on it instead of the truth.
    estimation: Option<Estimation>,
}

/// Called after every MuJoCo step with the simulation and each robot's share of the tick's plan (e.g. to
/// feed a state estimator the sensors a Go2 would report, next to MuJoCo's truth).
pub type StepObserver = Box<dyn FnMut(&TeamSim, &[RobotPlan; ROBOTS])>;

impl MujocoPlant {
    pub fn new(scene: &SceneParams, friction: FrictionParams, swing_height: f64) -> Result<MujocoPlant> {
        let sim = TeamSim::new(scene).map_err(|e| anyhow::anyhow!("MuJoCo scene: {e:?}"))?;
        let make = || -> Result<Box<Wbc>> {
            let wbc = Wbc::carrying(
                &scene.robot,
                scene.gravity,
                friction,
                scene.robot_mount,
                WbcGains::default(),
                WBC_DT,
            );
            Ok(Box::new(wbc.map_err(|e| anyhow::anyhow!("WBC: {e:?}"))?))
        };
        let mut plant = MujocoPlant {
            sim,
            wbc: [make()?, make()?],
            desc: scene.robot,
            follower: [PlanFollower::new(scene.robot.foot_radius, swing_height); ROBOTS],
            commands: [[JointCommand::default(); NUM_JOINTS]; ROBOTS],
            next_wbc: 0.0,
            trunk_z: [0.0; ROBOTS],
            tau_max: [[0.0; NUM_JOINTS]; ROBOTS],
            tau_demand: [[0.0; NUM_JOINTS]; ROBOTS],
            joint_margin: [f64::INFINITY; ROBOTS],
            observer: None,
            plan_delay: 0.0,
            previous: None,
            estimation: None,
        };
        plant.sim.reset();
        plant.sim.forward();
        Ok(plant)
    }

    pub fn sim(&self) -> &TeamSim {
        &self.sim
    }

    /// Calls `observer` after every MuJoCo step from now on (it does not act on the plant).
    pub fn observe(&mut self, observer: StepObserver) {
        self.observer = Some(observer);
    }

    /// Each tick's plan takes effect `delay` s after the measurement it starts from, the previous tick's
    /// followed (at the stage of the moment) until then: the robot's case, where a plan arrives a solve and
    /// a DDS hop after its measurement, in the lockstep loop (0 by default: a plan at once).
    pub fn delay_plans(&mut self, delay: f64) {
        self.plan_delay = delay;
    }

    /// From now on the controllers work on `estimation`'s estimates, started at MuJoCo's truth and updated
    /// at every WBC step, instead of on the truth.
    pub fn estimate_with(&mut self, mut estimation: Estimation) -> Result<()> {
        estimation.start(&self.sim, WBC_DT)?;
        self.estimation = Some(estimation);
        Ok(())
    }

    /// The dynamics module's `(q, v)` of robot `i` from MuJoCo's state.
    fn configuration(&self, i: usize) -> ([f64; NQ], [f64; NV]) {
        let s = self.sim.robot_state(i);
        let b = &s.base;
        let mut q = [0.0; NQ];
        q[..3].copy_from_slice(b.pos.as_slice());
        // MuJoCo (w, x, y, z) → (x, y, z, w).
        q[3..7].copy_from_slice(&[b.quat[1], b.quat[2], b.quat[3], b.quat[0]]);
        q[7..].copy_from_slice(&s.q);
        let mut v = [0.0; NV];
        v[..3].copy_from_slice(vec3::mul_t(&b.rot, b.lin_vel).as_slice());
        v[3..6].copy_from_slice(vec3::mul_t(&b.rot, b.ang_vel).as_slice());
        v[6..].copy_from_slice(&s.dq);
        (q, v)
    }

    /// One WBC step of every robot toward its share of the tick's plan; records the torque each command
    /// demands ([`FullOrder::tau_demand`]).
    fn control(&mut self, plans: &[RobotPlan; ROBOTS]) -> Result<()> {
        let t = self.sim.time();
        if let Some(e) = self.estimation.as_mut() {
            e.follow(&self.sim, plans)?;
        }
        for i in 0..ROBOTS {
            let ((q, v), feet) = match self.estimation.as_ref().and_then(|e| e.body(i)) {
                Some(body) => ((body.q, body.v), body.feet),
                None => (self.configuration(i), self.sim.foot_positions(i)),
            };
            let targets = self.follower[i].targets(&plans[i], t, &feet);
            let (cmd, info) = self.wbc[i]
                .step(&q, &v, &targets)
                .map_err(|e| anyhow::anyhow!("WBC of robot {}: {e:?}", i + 1))?;
            // The motor law at the state the WBC measured, with its QP torque as the feed-forward (the
            // command's `τ_ff` before the WBC's safety clip): the torque the WBC bounds.
            for (j, c) in cmd.iter().enumerate() {
                let (qj, vj) = (q[7 + j], v[6 + j]);
                let tau = info.tau[j] + c.pd_torque(qj, vj);
                self.tau_demand[i][j] = max_or_nan(self.tau_demand[i][j], tau.abs());
            }
            self.commands[i] = cmd;
        }
        Ok(())
    }

    /// The motor torques of the current commands at the current state, clipped to the limits.
    fn torques(&self) -> [[f64; NUM_JOINTS]; ROBOTS] {
        core::array::from_fn(|i| {
            let s = self.sim.robot_state(i);
            core::array::from_fn(|j| {
                let c = &self.commands[i][j];
                let tau = c.torque(s.q[j], s.dq[j]);
                let limit = self.wbc[i].torque_limit(j);
                tau.clamp(-limit, limit)
            })
        })
    }
}

impl TeamPlant for MujocoPlant {
    fn state(&self) -> [f64; NX] {
        self.sim.team_srb_state()
    }

    fn estimate(&self) -> Option<[f64; NX]> {
        self.estimation.as_ref().map(Estimation::team_state)
    }

    fn advance(&mut self, ts: f64, ctx: &TickContext, push: &dyn Fn(f64) -> Pushes) -> Result<TickReport> {
        let end = (ctx.tick + 1) as f64 * ts;
        let dt = self.sim.params().timestep;
        let mut report = TickReport {
            grf_applied: [[V3::zeros(); 4]; ROBOTS],
            lambda: [[0.0; 5]; ROBOTS],
            mount_error: 0.0,
        };
        self.tau_max = [[0.0; NUM_JOINTS]; ROBOTS];
        self.tau_demand = [[0.0; NUM_JOINTS]; ROBOTS];
        self.joint_margin = [f64::INFINITY; ROBOTS];
        let plans = core::array::from_fn(|i| {
            RobotPlan::from_nmpc(
                i,
                ctx.tick,
                ctx.tick as f64 * ts,
                ctx.problem,
                ctx.plan,
                ctx.planner,
                ctx.measured,
                (&ctx.grf[i], ctx.failed),
            )
        });
        let takes_effect = ctx.tick as f64 * ts + self.plan_delay;
        let mut steps = 0;
        while self.sim.time() < end - 0.5 * dt {
            if self.sim.time() >= self.next_wbc - 0.5 * dt {
                let active = match self.previous {
                    Some(previous) if self.sim.time() < takes_effect - 0.5 * dt => previous,
                    _ => plans,
                };
                self.control(&active)?;
                self.next_wbc = self.sim.time() + WBC_DT;
            }
            let tau = self.torques();
            for i in 0..ROBOTS {
                for j in 0..NUM_JOINTS {
                    self.tau_max[i][j] = max_or_nan(self.tau_max[i][j], tau[i][j].abs());
                }
            }
            self.sim.set_all_torques(&tau);
            let f = push(self.sim.time());
            for i in 0..ROBOTS {
                self.sim.set_robot_wrench(i, f[i], V3::zeros());
            }
            self.sim.set_payload_wrench(f[PAYLOAD], V3::zeros());
            self.sim.step();
            steps += 1;
            for i in 0..ROBOTS {
                let q = self.sim.robot_state(i).q;
                for (j, qj) in q.iter().enumerate() {
                    let m = self.desc.joint(j).margin(*qj);
                    // A NaN margin stays (the finite check below ends the run).
                    if m.is_nan() || m < self.joint_margin[i] {
                        self.joint_margin[i] = m;
                    }
                }
            }
            if let Some(observe) = self.observer.as_mut() {
                observe(&self.sim, &plans);
            }
            for i in 0..ROBOTS {
                let forces = self.sim.foot_forces(i);
                for l in 0..4 {
                    for c in 0..3 {
                        report.grf_applied[i][l][c] += forces[l][c];
                    }
                }
                report.mount_error = max_or_nan(report.mount_error, self.sim.mount_separation(i));
            }
            if !self.sim.team_srb_state().iter().all(|v| v.is_finite()) {
                anyhow::bail!("MuJoCo's state is not finite at t = {:.3} s", self.sim.time());
            }
        }
        self.previous = Some(plans);
        let n = steps.max(1) as f64;
        for f in report.grf_applied.iter_mut().flatten().flatten() {
            *f /= n;
        }
        for i in 0..ROBOTS {
            self.trunk_z[i] = self.sim.robot_state(i).base.pos[2];
        }
        Ok(report)
    }

    fn feet(&self) -> Option<[[Option<V3<f64>>; 4]; ROBOTS]> {
        if let Some(e) = &self.estimation {
            return Some(e.stance_contacts());
        }
        let r = self.desc.foot_radius;
        Some(
            [self.sim.foot_positions(0), self.sim.foot_positions(1)]
                .map(|robot: [V3<f64>; 4]| robot.map(|p| Some(V3::new(p[0], p[1], p[2] - r)))),
        )
    }

    fn full_order(&self) -> Option<FullOrder> {
        Some(FullOrder {
            trunk_z: self.trunk_z,
            tau_max: self.tau_max,
            tau_demand: self.tau_demand,
            joint_margin: self.joint_margin,
        })
    }
}

/// The MuJoCo scene of a scenario: its true payload and mounts, the robots standing at their home pose at
/// the start pose.
pub fn scene(setup: &Setup) -> Result<SceneParams> {
    let truth = setup.truth()?;
    let start = &setup.scenario.start;
    Ok(SceneParams {
        robot: setup.desc,
        robot_mount: truth.robot_mount,
        payload_mass: truth.payload.mass,
        payload_inertia: [
            truth.payload.inertia_body[(0, 0)],
            truth.payload.inertia_body[(1, 1)],
            truth.payload.inertia_body[(2, 2)],
        ],
        payload_mounts: truth.payload_mounts,
        payload_xy: start.payload_xy,
        payload_yaw: start.yaw,
        ..SceneParams::default()
    })
}

/// What separates the lockstep loop from the Go2 runtime, put into it on demand (default: neither).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LoopOptions {
    /// Each plan takes effect this long after its measurement (s, in `[0, ts)`;
    /// [`MujocoPlant::delay_plans`]).
    pub plan_delay: f64,
    /// The controllers work on the runtime's estimation ([`Estimation`]) instead of MuJoCo's truth.
    pub estimate: bool,
}

/// Runs `scenario` with the MuJoCo plant of [`scene`] under `options`.
pub fn run_mujoco(
    scenario: &Scenario,
    options: LoopOptions,
    on_tick: &mut dyn FnMut(u64, u64),
) -> Result<RunOutput> {
    let setup = Setup::new(scenario)?;
    let scene = scene(&setup)?;
    let mut plant = MujocoPlant::new(&scene, setup.model.friction, scenario.gait.swing_height_m)?;
    let ts = setup.model.team.ts;
    let delay = options.plan_delay;
    anyhow::ensure!(
        (0.0..ts).contains(&delay),
        "--plan-delay-ms must lie in [0, {:.1}) ms (the NMPC's period), got {}",
        ts * 1e3,
        delay * 1e3
    );
    plant.delay_plans(delay);
    if options.estimate {
        plant.estimate_with(Estimation::new(&setup.desc, scene.gravity, setup.model.team)?)?;
    }
    run_on(&setup, &mut plant, &ControllerKind::InProcess, on_tick)
}
