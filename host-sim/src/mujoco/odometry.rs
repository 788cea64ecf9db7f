//! The state estimator against MuJoCo's truth: the in-process closed loop ([`MujocoPlant`], controllers on
//! MuJoCo's true state) with one [`SrbEstimator`] per robot riding along, fed at 500 Hz what the bridge
//! publishes for a Go2 (`tandem-sim bridge`, [`super::bridge`]: IMU quaternion, gyroscope in trunk axes,
//! accelerometer = specific force of the trunk origin from the velocity's finite difference over the
//! 2 ms since the previous sample, joint angles and rates, all through `f32` as on the wire) and the stance
//! the runtime uses (the plan's contact and a foot force above a threshold, as `tandem-go2`'s robot loop).
//! The estimate does not act on the loop: what it drifts is the estimator's own error.
//!
//! Next to it, for every stance foot, what MuJoCo says the foot sphere's centre does (its velocity by
//! finite difference, what rolling without slipping would give) — the assumptions of leg odometry, measured.

use std::cell::RefCell;
use std::rc::Rc;

use anyhow::Result;
use tandem_core::control::estimator::{EstimatorMeasurement, EstimatorParams, SrbEstimator};
use tandem_core::dynamics::{Model, NQ};
use tandem_core::math::vec3::{self, V3};
use tandem_core::model::team::ROBOTS;
use tandem_core::robot::{RobotDescription, LEGS};
use tandem_mission::scenario::Scenario;
use tandem_mission::setup::Setup;

use super::estimation::measurement;
use super::plant::{scene, MujocoPlant};
use super::sim::TeamSim;
use crate::run::{run_on, ControllerKind, RunOutput};

/// MuJoCo steps per sensor sample (1 kHz / 500 Hz, as the bridge publishes).
pub const STEPS_PER_SAMPLE: u64 = 2;

/// One sensor sample's estimate next to the truth, per robot (base = trunk frame origin, world).
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    pub t: f64,
    pub truth_p: [V3<f64>; ROBOTS],
    pub truth_v: [V3<f64>; ROBOTS],
    /// The estimator's base position and velocity, per robot.
    pub est_p: [V3<f64>; ROBOTS],
    pub est_v: [V3<f64>; ROBOTS],
    pub stance: [[bool; 4]; ROBOTS],
}

/// A stance foot at one sample: MuJoCo's sphere-centre velocity and what rolling would give.
#[derive(Clone, Copy, Debug)]
pub struct FootSample {
    pub t: f64,
    pub robot: usize,
    pub leg: usize,
    /// Time since this foot entered stance (as the estimator counts stance), s.
    pub since_touchdown: f64,
    /// The sphere centre's world velocity (finite difference over the sample period), m/s.
    pub centre_v: V3<f64>,
    /// `ω_calf × (0, 0, r_foot)`: the centre's velocity if the sphere rolled without slipping, m/s.
    pub rolling_v: V3<f64>,
    /// The calf's angular velocity, world, rad/s.
    pub omega_calf: V3<f64>,
    /// The trunk's true world velocity, m/s.
    pub base_v: V3<f64>,
    /// The foot's normal force, N.
    pub force_z: f64,
}

/// The trace of [`run`]: the closed loop's own output, one [`Sample`] list per estimator variant, the
/// stance feet.
pub struct Trace {
    pub run: RunOutput,
    pub samples: Vec<Vec<Sample>>,
    pub feet: Vec<FootSample>,
}

/// The previous sample's time, trunk velocities and foot sphere centres (world).
#[derive(Clone, Copy)]
struct Previous {
    t: f64,
    base_v: [V3<f64>; ROBOTS],
    feet: [[V3<f64>; 4]; ROBOTS],
}

struct Rider {
    desc: RobotDescription,
    model: Model,
    com_base: V3<f64>,
    estimators: Vec<[SrbEstimator; ROBOTS]>,
    step: u64,
    prev: Option<Previous>,
    touchdown: [[Option<f64>; 4]; ROBOTS],
    samples: Vec<Vec<Sample>>,
    feet: Vec<FootSample>,
}

impl Rider {
    fn observe(&mut self, sim: &TeamSim, contact: [[bool; 4]; ROBOTS]) -> Result<()> {
        self.step += 1;
        if self.step % STEPS_PER_SAMPLE != 0 {
            return Ok(());
        }
        let t = sim.time();
        let states: [_; ROBOTS] = core::array::from_fn(|i| sim.robot_state(i));
        let truth_v: [V3<f64>; ROBOTS] = core::array::from_fn(|i| states[i].base.lin_vel);
        let truth_p: [V3<f64>; ROBOTS] = core::array::from_fn(|i| states[i].base.pos);
        let feet: [[V3<f64>; 4]; ROBOTS] = core::array::from_fn(|i| sim.foot_positions(i));
        let Some(Previous {
            t: t_prev,
            base_v: v_prev,
            feet: feet_prev,
        }) = self.prev
        else {
            // The first sample: every estimator starts at the truth.
            for est in &mut self.estimators {
                for i in 0..ROBOTS {
                    let b = &states[i].base;
                    let c = vec3::mul(&b.rot, self.com_base);
                    let p = vec3::add(b.pos, c);
                    let v = vec3::add(b.lin_vel, vec3::cross(b.ang_vel, c));
                    let th = tandem_core::math::rotation::zyx_angles(&b.rot);
                    let x = [
                        p[0],
                        p[1],
                        p[2],
                        th[0],
                        th[1],
                        th[2],
                        v[0],
                        v[1],
                        v[2],
                        b.ang_vel[0],
                        b.ang_vel[1],
                        b.ang_vel[2],
                    ];
                    est[i].reset(&x).map_err(|e| anyhow::anyhow!("reset: {e:?}"))?;
                }
            }
            self.prev = Some(Previous {
                t,
                base_v: truth_v,
                feet,
            });
            return Ok(());
        };
        let dt = t - t_prev;
        let m: [EstimatorMeasurement; ROBOTS] =
            core::array::from_fn(|i| measurement(sim, i, &contact[i], v_prev[i], dt));
        for (k, est) in self.estimators.iter_mut().enumerate() {
            let mut sample = Sample {
                t,
                truth_p,
                truth_v,
                est_p: [V3::zeros(); ROBOTS],
                est_v: [V3::zeros(); ROBOTS],
                stance: [m[0].stance, m[1].stance],
            };
            for i in 0..ROBOTS {
                est[i]
                    .update(dt, &m[i])
                    .map_err(|e| anyhow::anyhow!("estimator of robot {}: {e:?}", i + 1))?;
                (sample.est_p[i], sample.est_v[i]) = est[i].base();
            }
            self.samples[k].push(sample);
        }
        // The stance feet as MuJoCo has them.
        for i in 0..ROBOTS {
            let s = &states[i];
            let b = &s.base;
            let mut q = [0.0; NQ];
            q[..3].copy_from_slice(b.pos.as_slice());
            q[3..7].copy_from_slice(&[b.quat[1], b.quat[2], b.quat[3], b.quat[0]]);
            q[7..].copy_from_slice(&s.q);
            let kin = self
                .model
                .kinematics(&q)
                .map_err(|e| anyhow::anyhow!("kinematics: {e:?}"))?;
            for leg in LEGS {
                let l = leg.index();
                if !m[i].stance[l] {
                    self.touchdown[i][l] = None;
                    continue;
                }
                let since = t - *self.touchdown[i][l].get_or_insert(t);
                let omega_calf = (0..3).fold(b.ang_vel, |w, j| {
                    let k = leg.motor_index(j);
                    vec3::add(w, vec3::scale(kin.axes()[k], s.dq[k]))
                });
                self.feet.push(FootSample {
                    t,
                    robot: i,
                    leg: l,
                    since_touchdown: since,
                    centre_v: vec3::scale(vec3::sub(feet[i][l], feet_prev[i][l]), 1.0 / dt),
                    rolling_v: vec3::cross(omega_calf, V3::new(0.0, 0.0, self.desc.foot_radius)),
                    omega_calf,
                    base_v: b.lin_vel,
                    force_z: sim.foot_forces(i)[l][2],
                });
            }
        }
        self.prev = Some(Previous {
            t,
            base_v: truth_v,
            feet,
        });
        Ok(())
    }
}

/// Runs `scenario` in-process on MuJoCo (controllers on the truth) with one pair of estimators per entry
/// of `variants` riding along.
pub fn run(scenario: &Scenario, variants: &[EstimatorParams]) -> Result<Trace> {
    let setup = Setup::new(scenario)?;
    let desc = setup.desc;
    let gravity = scene(&setup)?.gravity;
    let estimators = variants
        .iter()
        .map(|p| -> Result<[SrbEstimator; ROBOTS]> {
            let e = SrbEstimator::new(&desc, gravity, *p).map_err(|e| anyhow::anyhow!("{e:?}"))?;
            Ok([e; ROBOTS])
        })
        .collect::<Result<Vec<_>>>()?;
    let rider = Rc::new(RefCell::new(Rider {
        desc,
        model: Model::new(&desc, gravity).map_err(|e| anyhow::anyhow!("{e:?}"))?,
        com_base: setup.srb.com_base,
        estimators,
        step: 0,
        prev: None,
        touchdown: [[None; 4]; ROBOTS],
        samples: vec![Vec::new(); variants.len()],
        feet: Vec::new(),
    }));
    let error = Rc::new(RefCell::new(None));
    let mut plant = MujocoPlant::new(
        &scene(&setup)?,
        setup.model.friction,
        scenario.gait.swing_height_m,
    )?;
    {
        let (rider, error) = (rider.clone(), error.clone());
        plant.observe(Box::new(move |sim, plans| {
            if error.borrow().is_some() {
                return;
            }
            // In the lockstep loop a tick's plan is always in its first stage.
            let contact = [plans[0].contact[0], plans[1].contact[0]];
            if let Err(e) = rider.borrow_mut().observe(sim, contact) {
                *error.borrow_mut() = Some(e);
            }
        }));
    }
    let out = run_on(&setup, &mut plant, &ControllerKind::InProcess, &mut |_, _| {})?;
    if let Some(e) = error.borrow_mut().take() {
        return Err(e);
    }
    drop(plant);
    let rider = Rc::try_unwrap(rider)
        .map_err(|_| anyhow::anyhow!("observer still held"))?
        .into_inner();
    Ok(Trace {
        run: out,
        samples: rider.samples,
        feet: rider.feet,
    })
}

/// Horizontal drift of robot `robot`'s base estimate over `[t0, t1]`: the least-squares slope of the
/// horizontal position error (estimate − truth) against time, m/s, and the error's change from the
/// window's first sample to its last, m (both the norm of the x, y vector). See [`drift_xy`].
pub fn drift(samples: &[Sample], robot: usize, t0: f64, t1: f64) -> (f64, f64) {
    let (rate, change) = drift_xy(samples, robot, t0, t1);
    (rate[0].hypot(rate[1]), change[0].hypot(change[1]))
}

/// [`drift`] per axis, signed (x, y; positive: the estimate runs ahead along that axis). NaN with
/// fewer than two samples in the window.
pub fn drift_xy(samples: &[Sample], robot: usize, t0: f64, t1: f64) -> ([f64; 2], [f64; 2]) {
    let w: Vec<&Sample> = samples.iter().filter(|s| s.t >= t0 && s.t <= t1).collect();
    if w.len() < 2 {
        return ([f64::NAN; 2], [f64::NAN; 2]);
    }
    let err = |s: &Sample, k: usize| s.est_p[robot][k] - s.truth_p[robot][k];
    let n = w.len() as f64;
    let tm = w.iter().map(|s| s.t).sum::<f64>() / n;
    let slope = |k: usize| {
        let em = w.iter().map(|s| err(s, k)).sum::<f64>() / n;
        let num: f64 = w.iter().map(|s| (s.t - tm) * (err(s, k) - em)).sum();
        let den: f64 = w.iter().map(|s| (s.t - tm) * (s.t - tm)).sum();
        num / den
    };
    let (a, b) = (w[0], w[w.len() - 1]);
    let change = |k: usize| err(b, k) - err(a, k);
    ([slope(0), slope(1)], [change(0), change(1)])
}
