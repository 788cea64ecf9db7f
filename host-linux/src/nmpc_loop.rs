//! The NMPC's loop (its own thread, 60 Hz): once both robots stand, every tick it takes their latest SRB
//! estimates, reconstructs the payload's state from them (as the paper does), solves the NMPC warm-started
//! from its last plan under a time budget inside its period, and hands each robot's share of the plan to
//! its loop through a triple buffer. A failed solve holds the last good GRFs and restarts cold; a run of
//! them ([`NmpcLoop::max_failures`]) stops the team. It also publishes the barrier values of the
//! estimated bodies for the robots' monitors.
//!
//! The barrier distance its rows keep grows with the estimates' uncertainty: `d = d_base + k σ`, `σ` the
//! worse robot's position standard deviation, so that the certificate covers the estimate's error however
//! long the run (with a pose source σ stays at about its accuracy; on leg odometry alone it grows with the
//! distance walked). Past [`Margin::hold_std`] the team holds: the planner stops the reference where it
//! is and the gait stands.
//!
//! With `[controller] estimate_payload` it estimates the payload's mass every tick from the interval since
//! the last: the team's states at its ends and each robot's mean commanded foot forces over it (the
//! difference of the impulses its loop publishes, [`Impulse`]), and hands the NMPC's model the estimate
//! and the force weights for it ([`PayloadEstimator::apply`]) before it plans.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tandem_core::control::follow::{hold_grfs, RobotPlan};
use tandem_core::control::payload::{PayloadEstimator, PayloadSample};
use tandem_core::control::planner::Planner;
use tandem_core::control::reconstruct::payload_state;
use tandem_core::control::safety::Fault;
use tandem_core::math::vec3::V3;
use tandem_core::model::barrier::{min_h_body, CbfParams};
use tandem_core::model::problem::ModelParams;
use tandem_core::model::srb::NX_SRB;
use tandem_core::model::team::{state_offset, Stance, BODIES, LEGS, NX, PAYLOAD, ROBOTS};
use tandem_core::nmpc::{Nmpc, Options, Start};

use crate::clock::Ticker;
use crate::inject::{Acted, Fuse, Injected};
use crate::robot_loop::{Estimate, Impulse, Shared};
use crate::stop::Reason;
use crate::supervisor::NMPC;
use crate::telemetry::{EventKind, NmpcRecord, Record, Sink};

/// How the barrier distance follows the estimates' uncertainty.
#[derive(Clone, Copy, Debug)]
pub struct Margin {
    /// `d_base`: the scenario's `d_thr`, the controller's margin and the runtime's fixed estimation margin.
    pub base: f64,
    /// `k`: standard deviations of the position added.
    pub sigmas: f64,
    /// Standard deviation (m) past which the team holds.
    pub hold_std: f64,
}

impl Margin {
    /// The barrier distance for a position standard deviation `std` (m).
    pub fn distance(&self, std: f64) -> f64 {
        self.base + self.sigmas * std
    }
}

pub struct NmpcLoop {
    pub model: ModelParams,
    pub margin: Margin,
    pub planner: Planner,
    /// The payload's estimator, when the scenario asks for it; its mass (and the weights for it) become the
    /// planner's every tick.
    pub payload: Option<PayloadEstimator>,
    pub options: Options,
    /// `h` as the scenario defines safety (the NMPC's rows may carry a margin on top).
    pub safety: CbfParams,
    pub obstacles: Vec<[f64; 2]>,
    pub shared: Arc<Shared>,
    pub sink: Sink,
    pub estimates: [triple_buffer::Output<Estimate>; ROBOTS],
    pub plans: [triple_buffer::Input<Option<RobotPlan>>; ROBOTS],
    /// A solve stops after the iteration that ends past this.
    pub budget: Duration,
    /// Failed solves in a row that stop the team.
    pub max_failures: u32,
    /// A test's injected fault in this loop, if any ([`crate::inject`]).
    pub fuse: Fuse,
}

impl NmpcLoop {
    /// Waits for both robots to stand, then plans until the team stops.
    pub fn run(&mut self) -> anyhow::Result<()> {
        while !self.shared.ready.iter().all(|r| r.load(Ordering::Relaxed)) {
            if self.shared.stop.reason().is_some() || self.shared.exit.load(Ordering::Relaxed) {
                return Ok(());
            }
            self.shared.beats.beat(NMPC);
            std::thread::sleep(Duration::from_millis(2));
        }
        let mut failures = 0;
        let mut solver = Box::new(Nmpc::new(self.options));
        let mut ticker = Ticker::new(Duration::from_secs_f64(self.model.team.ts));
        let mut grf = [[V3::zeros(); LEGS]; ROBOTS];
        let mut cold = true;
        // Where the payload estimator's next sample interval begins: this tick's.
        let mut interval: Option<IntervalStart> = None;
        self.sink.event(
            None,
            0.0,
            EventKind::Phase {
                phase: crate::telemetry::Phase::Follow,
            },
        );
        while self.shared.stop.reason().is_none() && !self.shared.exit.load(Ordering::Relaxed) {
            let wake = ticker.wait();
            self.shared.beats.beat(NMPC);
            let fail_solve = match self.fuse.act(ticker.time()) {
                Acted::Error => anyhow::bail!("injected error at {} s", ticker.time()),
                Acted::Return => return Ok(()),
                Acted::Own(Injected::FailSolves) => true,
                Acted::Own(_) | Acted::Nothing => false,
            };
            // The gait's tick: the plans' count, so that a late tick shifts the schedule, not skips it.
            let tick = ticker.tick() - 1;
            if wake.stalled {
                self.sink.event(
                    None,
                    ticker.time(),
                    EventKind::Stall {
                        late_ms: wake.late_s * 1e3,
                    },
                );
            }
            let est: [Estimate; ROBOTS] = core::array::from_fn(|i| *self.estimates[i].read());
            let mut x = [0.0; NX];
            for (i, e) in est.iter().enumerate() {
                x[state_offset(i)..state_offset(i) + NX_SRB].copy_from_slice(&e.x);
            }
            payload_state(&self.model.team, &mut x);
            let impulse = est.map(|e| e.impulse);
            if let (Some(payload), Some(from)) = (self.payload.as_mut(), &interval) {
                if let Some((grf, dt)) = mean_forces(&from.impulse, &impulse) {
                    payload.update(&PayloadSample {
                        dt,
                        before: &from.x,
                        after: &x,
                        grf: &grf,
                        stance: &from.stance,
                    });
                    payload.apply(&mut self.planner.model);
                }
            }
            for (i, e) in est.iter().enumerate() {
                for (l, foot) in e.feet.iter().enumerate() {
                    if let Some(foot) = foot {
                        self.planner.correct_stance_foot(tick, i, l, *foot);
                    }
                }
            }
            let position_std = est.iter().fold(0.0f64, |m, e| m.max(e.position_std));
            self.planner.model.cbf.d_thr = self.margin.distance(position_std);
            let was_holding = self.planner.holding_since().is_some();
            let lost = position_std > self.margin.hold_std;
            if lost && !was_holding {
                self.planner.hold(tick, &x);
            }
            let mut problem = self.planner.problem(tick, &x);
            // Kept only for an estimator to sample.
            interval = self.payload.is_some().then(|| IntervalStart {
                x,
                impulse,
                stance: problem.stages[0],
            });
            if fail_solve {
                problem.x0[0] = f64::NAN;
            }
            if !was_holding && self.planner.holding_since().is_some() {
                let (reason, value) = if lost {
                    ("position_uncertainty", position_std)
                } else {
                    ("goal", self.planner.progress_of(&x))
                };
                self.sink
                    .event(None, ticker.time(), EventKind::Hold { reason, value });
            }
            let t0 = Instant::now();
            let start = if cold { Start::Cold } else { Start::Shifted };
            let info = solver.solve_until(&problem, start, &mut || t0.elapsed() >= self.budget);
            let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
            let plan = solver.trajectory();
            cold = hold_grfs(info.status.outcome(), &plan, &mut grf);
            failures = if cold { failures + 1 } else { 0 };
            if failures >= self.max_failures {
                let fault = Fault::SolveFailures { count: failures };
                self.sink
                    .event(None, ticker.time(), EventKind::Fault { fault: fault.into() });
                self.shared.stop.request(Reason::NmpcFault);
            }
            for i in 0..ROBOTS {
                self.plans[i].write(Some(RobotPlan::from_nmpc(
                    i,
                    tick,
                    est[i].t,
                    &problem,
                    &plan,
                    &self.planner,
                    &x,
                    (&grf[i], cold),
                )));
            }
            let min_h: [f64; BODIES] =
                core::array::from_fn(|b| min_h_body(&self.safety, &x, b, &self.obstacles));
            for i in 0..ROBOTS {
                let h = min_h[i].min(min_h[PAYLOAD]);
                let h = if h.is_finite() || h.is_nan() { h } else { f64::NAN };
                self.shared.min_h[i].store(h.to_bits(), Ordering::Relaxed);
            }
            self.sink.send(Record::Nmpc(NmpcRecord {
                tick,
                t: ticker.time(),
                mono_ns: tandem_dds::monotonic_ns(),
                late_ms: wake.late_s * 1e3,
                missed: wake.missed,
                x,
                plan_p: plan
                    .x
                    .map(|xk| core::array::from_fn(|b| core::array::from_fn(|c| xk[state_offset(b) + c]))),
                solve_ms,
                barrier_distance_m: problem.model.cbf.d_thr,
                position_std_m: est.map(|e| e.position_std),
                holding: self.planner.holding_since().is_some(),
                iterations: info.iterations,
                status: info.status.as_str(),
                min_h,
                payload_estimate: self.payload.as_ref().map(|p| p.estimate()),
            }));
        }
        Ok(())
    }
}

/// One end of the payload estimator's sample interval: the team's state, each robot's impulse and the
/// stance the NMPC planned the interval with (its problem's first stage).
struct IntervalStart {
    x: [f64; NX],
    impulse: [Option<Impulse>; ROBOTS],
    stance: Stance,
}

/// Every robot's mean foot forces (world frame, N) between its impulses `before` and `after`, and the
/// interval's length (s): the robots' mean. `None` when a robot's forces are not known over the interval
/// or no time passed for one: the sample is skipped.
///
/// The length is each robot's own clock, not the NMPC's nor the robot loops' (those run on through the
/// freezes of a simulator or the states a robot did not send, in which its velocities did not change).
/// The two robots' intervals differ by when their last states came (a WBC period at most, against the
/// NMPC's 16.7 ms): that changes the accelerations the estimator derives from one length, terms far below
/// gravity's, not the forces, each the mean over its own robot's interval.
fn mean_forces(
    before: &[Option<Impulse>; ROBOTS],
    after: &[Option<Impulse>; ROBOTS],
) -> Option<([[V3<f64>; LEGS]; ROBOTS], f64)> {
    let mut grf = [[V3::zeros(); LEGS]; ROBOTS];
    let mut dt = 0.0;
    for i in 0..ROBOTS {
        let (f, d) = after[i]?.mean_since(&before[i]?)?;
        grf[i] = f;
        dt += d / ROBOTS as f64;
    }
    Some((grf, dt))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An impulse of `feet` (N s) over `duration` (s) in the stretch begun at `since`.
    fn impulse(feet: f64, duration: f64, since: f64) -> Option<Impulse> {
        Some(Impulse {
            feet: core::array::from_fn(|l| V3::new(0.1 * feet, 0.0, feet + l as f64)),
            duration,
            since,
        })
    }

    /// Each robot's mean forces are its own impulse over its own interval; the sample's length is the
    /// robots' mean. A robot whose forces were unknown at either end, or a new stretch, skips the sample.
    #[test]
    fn the_mean_forces_are_each_robots_impulse_over_its_interval() {
        let before = [impulse(10.0, 1.0, 0.5), impulse(20.0, 1.2, 0.6)];
        let after = [impulse(13.0, 1.016, 0.5), impulse(26.0, 1.218, 0.6)];
        let (grf, dt) = mean_forces(&before, &after).unwrap();
        let intervals = [0.016, 0.018];
        assert!((dt - 0.5 * (intervals[0] + intervals[1])).abs() < 1e-12, "{dt}");
        for i in 0..ROBOTS {
            let (b, a) = (before[i].unwrap(), after[i].unwrap());
            for l in 0..LEGS {
                let want = (a.feet[l] - b.feet[l]) / intervals[i];
                assert!((grf[i][l] - want).norm() < 1e-9, "robot {i} foot {l}");
            }
        }
        assert!(mean_forces(&before, &[after[0], None]).is_none());
        assert!(mean_forces(&[None, before[1]], &after).is_none());
        assert!(mean_forces(&before, &[after[0], impulse(26.0, 1.218, 0.9)]).is_none());
        assert!(mean_forces(&before, &before).is_none());
    }
}
