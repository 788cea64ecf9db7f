//! The Go2 runtime's state estimation inside the lockstep loop (`tandem-sim run --plant mujoco
//! --estimate`): each robot's [`SrbEstimator`] fed at the WBC's 500 Hz the sample the bridge publishes
//! for a Go2 ([`measurement`]: IMU, encoders through `f32`, stance from the plan and the foot force), and
//! the controllers working on what it says instead of MuJoCo's truth — the NMPC's team state (the payload
//! reconstructed from the two robots, as the runtime does), the planner's stance feet, the WBC's state and
//! feet. What it leaves out of the runtime: the pose source (leg odometry and the IMU only), DDS and
//! threads.

use anyhow::Result;
use tandem_core::control::estimator::{BodyState, EstimatorMeasurement, EstimatorParams, SrbEstimator};
use tandem_core::control::follow::RobotPlan;
use tandem_core::control::reconstruct::payload_state;
use tandem_core::math::vec3::{self, V3};
use tandem_core::model::srb::NX_SRB;
use tandem_core::model::team::{state_offset, TeamParams, LEGS, NX, ROBOTS};
use tandem_core::robot::RobotDescription;

use super::sim::TeamSim;

/// The runtime's default foot-force threshold of contact, N (`robot[].contact_force`).
pub const CONTACT_FORCE: f64 = 20.0;

/// The bridge's sensor sample of robot `i` (through `f32`, as on the wire), with the stance of the
/// runtime's robot loop: the gait's `contact` and a foot force above [`CONTACT_FORCE`]. `v_prev`, `dt`:
/// the trunk velocity at the previous sample and the time since (the accelerometer's finite difference).
pub fn measurement(
    sim: &TeamSim,
    i: usize,
    contact: &[bool; LEGS],
    v_prev: V3<f64>,
    dt: f64,
) -> EstimatorMeasurement {
    let s = sim.robot_state(i);
    let b = &s.base;
    let g = sim.params().gravity;
    let a = vec3::scale(vec3::sub(b.lin_vel, v_prev), 1.0 / dt);
    let w = |v: V3<f64>| v.map(|c| f64::from(c as f32));
    let forces = sim.foot_forces(i);
    EstimatorMeasurement {
        quaternion: b.quat.map(|c| f64::from(c as f32)),
        gyro: w(vec3::mul_t(&b.rot, b.ang_vel)),
        accel: w(vec3::mul_t(&b.rot, V3::new(a[0], a[1], a[2] + g))),
        q: s.q.map(|c| f64::from(c as f32)),
        dq: s.dq.map(|c| f64::from(c as f32)),
        // The bridge rounds the force to whole newtons.
        stance: core::array::from_fn(|l| contact[l] && forces[l][2].round() > CONTACT_FORCE),
    }
}

/// Both robots' estimators and what they last said.
pub struct Estimation {
    team: TeamParams,
    estimators: [SrbEstimator; ROBOTS],
    /// The previous sample's time and true trunk velocities.
    previous: Option<(f64, [V3<f64>; ROBOTS])>,
    body: [Option<BodyState>; ROBOTS],
}

impl Estimation {
    pub fn new(desc: &RobotDescription, gravity: f64, team: TeamParams) -> Result<Estimation> {
        // The runtime's defaults: the feet roll with their geometric radius.
        let params = EstimatorParams {
            rolling_radius: desc.foot_radius,
            ..EstimatorParams::default()
        };
        let e = SrbEstimator::new(desc, gravity, params).map_err(|e| anyhow::anyhow!("estimator: {e:?}"))?;
        Ok(Estimation {
            team,
            estimators: [e; ROBOTS],
            previous: None,
            body: [None; ROBOTS],
        })
    }

    /// Starts every estimate at MuJoCo's truth, as the runtime starts its odometry where the mission says
    /// the robot stands, with a first sample of the robots standing on all feet (`dt` the sampling period):
    /// the NMPC's first tick has an estimate to start from.
    pub fn start(&mut self, sim: &TeamSim, dt: f64) -> Result<()> {
        for (i, e) in self.estimators.iter_mut().enumerate() {
            e.reset(&sim.robot_srb_state(i))
                .map_err(|e| anyhow::anyhow!("estimator of robot {}: {e:?}", i + 1))?;
        }
        // At rest: the previous sample `dt` earlier at the same velocities.
        let v = core::array::from_fn(|i| sim.robot_state(i).base.lin_vel);
        self.previous = Some((sim.time() - dt, v));
        self.sample(sim, &[[true; LEGS]; ROBOTS])
    }

    /// Takes every robot's sample at the simulation's time, the gait's contacts those of `plans` at that
    /// time, and updates its estimate.
    pub fn follow(&mut self, sim: &TeamSim, plans: &[RobotPlan; ROBOTS]) -> Result<()> {
        let t = sim.time();
        // The WBC's first step comes at the start's own time: nothing new to sample.
        if self.previous.is_some_and(|(t_prev, _)| t <= t_prev) {
            return Ok(());
        }
        self.sample(sim, &core::array::from_fn(|i| plans[i].contact_at(t)))
    }

    /// One sample of every robot with the gait's `contacts`, integrated since the previous one.
    fn sample(&mut self, sim: &TeamSim, contacts: &[[bool; LEGS]; ROBOTS]) -> Result<()> {
        let t = sim.time();
        let truth_v: [V3<f64>; ROBOTS] = core::array::from_fn(|i| sim.robot_state(i).base.lin_vel);
        let Some((t_prev, v_prev)) = self.previous else {
            anyhow::bail!("the estimation was not started");
        };
        let dt = t - t_prev;
        for i in 0..ROBOTS {
            let m = measurement(sim, i, &contacts[i], v_prev[i], dt);
            let e = &mut self.estimators[i];
            let body = e.update(dt, &m).and_then(|_| e.body_state(&m));
            self.body[i] = Some(body.map_err(|e| anyhow::anyhow!("estimator of robot {}: {e:?}", i + 1))?);
        }
        self.previous = Some((t, truth_v));
        Ok(())
    }

    /// Robot `i`'s whole-body state at the last sample (`None` before the first).
    pub fn body(&self, i: usize) -> Option<&BodyState> {
        self.body[i].as_ref()
    }

    /// The team's state from the estimates, the payload reconstructed from the robots'.
    pub fn team_state(&self) -> [f64; NX] {
        let mut x = [0.0; NX];
        for (i, e) in self.estimators.iter().enumerate() {
            x[state_offset(i)..state_offset(i) + NX_SRB].copy_from_slice(e.state());
        }
        payload_state(&self.team, &mut x);
        x
    }

    /// The contact points of every robot's stance feet at the last sample (as the runtime hands them to
    /// the planner).
    pub fn stance_contacts(&self) -> [[Option<V3<f64>>; LEGS]; ROBOTS] {
        core::array::from_fn(|i| self.body[i].map_or([None; LEGS], |b| b.stance_contacts()))
    }
}
