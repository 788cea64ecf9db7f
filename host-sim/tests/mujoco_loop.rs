//! The whole stack on the full-order plant: two Go2s and the payload in MuJoCo at 1 kHz, a whole-body
//! controller per robot at 500 Hz, the NMPC at 60 Hz (`tandem-sim run --plant mujoco`). Every check reads
//! MuJoCo's own body states: `h` from the robots' and the payload's positions, trunk heights from the
//! trunk bodies; torques as the WBC demanded them of MuJoCo's motors (the motor law at the state each
//! WBC step measured), before the motors' clip.
#![cfg(feature = "mujoco")]

use tandem_core::control::safety::SafetyLimits;
use tandem_core::math::max_or_nan;
use tandem_core::robot::{RobotDescription, LEGS};
use tandem_core::wbc::torque_row_slack;
use tandem_mission::scenario::{ForceBound, Scenario};
use tandem_sim::mujoco::plant::{run_mujoco, LoopOptions};
use tandem_sim::run::{PayloadEstimateSummary, RunOutput};

fn shipped(name: &str) -> Scenario {
    Scenario::read(&tandem_testkit::shipped_scenario(name)).unwrap()
}

fn simulate(s: &Scenario) -> RunOutput {
    run_mujoco(s, LoopOptions::default(), &mut |_, _| {}).unwrap()
}

/// Both robots up all the way (trunk above `min_trunk`), no joint torque demanded beyond its limit, and
/// no joint as near the end of its range as the Go2 runtime's `joint_margin_rad`, where it would fault.
/// The demand is the motor law at the state each WBC step measured, with the WBC's QP torque as the
/// feed-forward: what the controller asked of the motor, which its QP bounds (the applied torques are
/// clipped, within the limits by construction; between WBC steps the drivers' PD acts on fresher states
/// and the clip there is the driver's). It may pass a limit by what the WBC's QP leaves of a violated row,
/// [`torque_row_slack`].
fn assert_up_and_within_limits(out: &RunOutput, min_trunk: f64) {
    let desc = RobotDescription::go2();
    let limits: Vec<f64> = LEGS
        .iter()
        .flat_map(|l| desc.leg(*l).joints.iter().map(|j| j.torque_limit))
        .collect();
    let lowest = out
        .steps
        .iter()
        .flat_map(|s| s.trunk_z.unwrap())
        .fold(f64::INFINITY, f64::min);
    // The largest demand against its limit (NaN wins), where it was, and the ticks with any beyond.
    let (mut worst, mut at, mut over) = (0.0_f64, (0.0, 0, 0), 0);
    for s in &out.steps {
        let mut beyond = false;
        for (i, robot) in s.tau_demand.unwrap().iter().enumerate() {
            for (j, tau) in robot.iter().enumerate() {
                let ratio = tau / limits[j];
                beyond |= ratio.is_nan() || *tau > limits[j] + torque_row_slack();
                if !worst.is_nan() && (ratio.is_nan() || ratio > worst) {
                    (worst, at) = (ratio, (s.t, i + 1, j));
                }
            }
        }
        over += usize::from(beyond);
    }
    let (t, margin) = out
        .steps
        .iter()
        .flat_map(|s| s.joint_margin.unwrap().map(|m| (s.t, m)))
        .fold((0.0, f64::INFINITY), |w, (t, m)| {
            if m < w.1 || m.is_nan() {
                (t, m)
            } else {
                w
            }
        });
    // Where it is, and how far beyond (or short of) its limit, N m.
    let excess = (worst - 1.0) * limits[at.2];
    let by = if excess > 0.0 {
        format!("{excess:.1e} N m beyond")
    } else {
        format!("{:.2} N m short", -excess)
    };
    let worst = format!(
        "{:.4} % of its limit ({by}; robot {} joint {} at t = {:.3} s)",
        100.0 * worst,
        at.1,
        at.2,
        at.0
    );
    println!(
        "{}: lowest trunk {lowest:.3} m, largest torque demanded {worst}, smallest joint margin \
         {margin:.3} rad at {t:.2} s, aborted {:?}",
        out.summary.scenario, out.summary.aborted
    );
    assert!(
        over == 0,
        "{over} ticks demand a torque beyond its limit, at most {worst}"
    );
    assert!(out.summary.aborted.is_none(), "{:?}", out.summary.aborted);
    assert!(lowest > min_trunk, "a trunk went down to {lowest} m");
    let runtime = SafetyLimits::default().joint_margin_rad;
    assert!(
        margin >= runtime,
        "t = {t}: a joint {margin} rad from its limit (the runtime faults at {runtime})"
    );
}

fn payload_drift(out: &RunOutput) -> f64 {
    let (a, b) = (&out.steps[0].x[2], &out.steps.last().unwrap().x[2]);
    (b[0] - a[0]).hypot(b[1] - a[1])
}

/// Standing up from the home pose: the controllers take the team from the keyframe and hold it.
#[test]
fn the_team_stands_from_the_home_pose() {
    let mut s = shipped("exp1");
    s.goal.payload_xy = s.start.payload_xy;
    s.duration_s = 3.0;
    s.gait.stand_s = 3.0;
    s.obstacles.clear();
    let out = simulate(&s);
    assert_up_and_within_limits(&out, 0.27);
    assert!(payload_drift(&out) < 0.01, "drifted {} m", payload_drift(&out));
}

/// Trotting in place for 10 s: both robots trot, the team stays within 0.1 m of where it started.
#[test]
fn the_team_trots_in_place_without_drifting() {
    let mut s = shipped("exp1");
    s.goal.payload_xy = s.start.payload_xy;
    // A zero tolerance keeps the team trotting at its goal rather than standing.
    s.goal.tolerance_m = 0.0;
    s.duration_s = 10.5;
    s.obstacles.clear();
    let out = simulate(&s);
    assert_up_and_within_limits(&out, 0.18);
    // It does trot: after the stand, every tick has exactly two feet down per robot.
    let trotting = out.steps.iter().filter(|st| st.t >= s.gait.stand_s);
    assert!(trotting.clone().count() >= 600);
    assert!(trotting
        .clone()
        .all(|st| st.contact.iter().all(|c| c.iter().filter(|x| **x).count() == 2)));
    // And the feet really leave the ground: MuJoCo reports no force on a swing foot most of the time.
    let airborne = trotting
        .flat_map(|st| (0..4).map(move |l| (st, l)))
        .filter(|(st, l)| !st.contact[0][*l]);
    let (n, free) = airborne.fold((0, 0), |(n, f), (st, l)| {
        (n + 1, f + usize::from(st.grf[0][l][2] < 1.0))
    });
    assert!(
        free as f64 > 0.9 * n as f64,
        "{free} of {n} swing samples without ground force"
    );
    let drift = payload_drift(&out);
    println!(
        "trot in place: payload drifted {drift:.4} m in {} s",
        s.duration_s
    );
    assert!(drift < 0.1);
}

/// Scenario `name` in MuJoCo with plans `plan_delay` s late: both robots up all the way, the team at the
/// goal, no margin ever breached, a hold at the goal, and from a second into it the payload within the
/// goal tolerance (2.0, 3.2 and 2.3 cm at most measured in exp1, exp2 and exp2 with plans 12 ms late). And
/// it stands holding the payload: all feet down in the plan from the halt on, and from its third tick on
/// every foot carries load in MuJoCo (at least 25.5, 26.0 and 24.4 N measured; the lightest foot reads 0 N
/// at the halt's tick and 5–57 N at the next).
fn carried(name: &str, plan_delay: f64) -> RunOutput {
    carried_scenario(&shipped(name), plan_delay)
}

/// [`carried`] for a scenario given whole; returns the run.
fn carried_scenario(scenario: &Scenario, plan_delay: f64) -> RunOutput {
    let name = &scenario.name;
    let options = LoopOptions {
        plan_delay,
        ..LoopOptions::default()
    };
    let out = run_mujoco(scenario, options, &mut |_, _| {}).unwrap();
    let sum = &out.summary;
    println!(
        "{name}: reached {} ({:.3} m), min h {:?} m, solve median {:.2} ms, mount error {:.1e} m",
        sum.reached_goal,
        sum.final_distance_to_goal_m,
        sum.min_h_m,
        sum.solve_ms.median,
        sum.max_mount_error_m
    );
    assert_up_and_within_limits(&out, 0.18);
    assert!(sum.reached_goal, "{sum:?}");
    assert!(sum.min_h_m.unwrap() >= 0.0, "{sum:?}");
    let held = sum.held_at_s.expect("the team never held at the goal");
    let goal = scenario.goal.payload_xy;
    for st in out.steps.iter().filter(|st| st.t > held + 1.0) {
        let d = (st.x[2][0] - goal[0]).hypot(st.x[2][1] - goal[1]);
        assert!(d < scenario.goal.tolerance_m, "t = {}: {d} m", st.t);
    }
    let ts = out.header.ts;
    for st in out.steps.iter().filter(|st| st.t > held - 1e-9) {
        assert!(st.contact.iter().flatten().all(|&c| c), "t = {}", st.t);
        let loaded = st.grf.iter().flatten().all(|f| f[2] > 5.0);
        assert!(st.t < held + 1.5 * ts || loaded, "t = {}: {:?}", st.t, st.grf);
    }
    out
}

#[test]
fn exp1_in_mujoco() {
    carried("exp1", 0.0);
}

/// exp2 with the model fixed at 5 kg, and with `[controller] estimate_payload`: each carried as [`carried`]
/// asserts; the estimate — from MuJoCo's contact forces and its robots' states, legs with mass included —
/// within 10 % of the true 11.2 kg in under 3 s of walking and within 2 % at the end; and with it the
/// velocity tracks the reference more closely and the smallest `h` is no smaller than with the fixed model.
/// Measured (one run each): velocity RMSE 0.141 against 0.146 m/s, min h 6.1 against 3.7 mm. With the 5 kg
/// model's cost weights kept for the estimate, instead of weights per kilogram carried
/// ([`PayloadEstimator::apply`]), the RMSE was 0.149, worse than the fixed model's.
///
/// [`PayloadEstimator::apply`]: tandem_core::control::payload::PayloadEstimator::apply
#[test]
fn exp2_in_mujoco_fixed_and_with_the_payload_estimated() {
    let fixed = carried("exp2", 0.0).summary;
    let mut scenario = shipped("exp2");
    scenario.controller.estimate_payload = true;
    let out = carried_scenario(&scenario, 0.0);
    let e = estimate_within(&out, 11.2);
    let walking = e.time_to_within_10pct_s.expect("within 10 % to the end") - scenario.gait.stand_s;
    assert!(walking < 3.0, "{walking} s of walking: {e:?}");
    let est = &out.summary;
    println!(
        "velocity RMSE {:.4} (fixed {:.4}) m/s; min h {:?} (fixed {:?}) m",
        est.velocity_rmse_mps, fixed.velocity_rmse_mps, est.min_h_m, fixed.min_h_m
    );
    assert!(
        est.velocity_rmse_mps < fixed.velocity_rmse_mps,
        "{est:?}\n{fixed:?}"
    );
    assert!(
        est.min_h_m.unwrap() >= fixed.min_h_m.unwrap(),
        "{est:?}\n{fixed:?}"
    );
}

/// The summary's payload estimate of `out`, asserted within 2 % of `truth` (kg) at the end.
fn estimate_within(out: &RunOutput, truth: f64) -> PayloadEstimateSummary {
    let e = out
        .summary
        .payload_estimate
        .clone()
        .expect("the summary's payload estimate");
    println!("{}: {e:?}", out.summary.scenario);
    assert!((e.final_mass_kg - truth).abs() < 0.02 * truth, "{e:?}");
    e
}

/// `exp1_heavy`, twice a robot's mass through exp1's layout: a 30 kg payload (197 % of a 15.2 kg Go2; the
/// paper's heaviest was 11.2 kg, 74.67 %) under the 5 kg model with the estimate and the NMPC's force bound
/// at what the motors push (`fz_max = "motors"`, 248 N), carried with every criterion of [`carried`], the
/// estimate within 2 %. The README's heavy-payload sweep carries every mass it tries this way, up to 50 kg;
/// with the paper's 150 N bound the estimate carried up to 17.5 kg.
#[test]
fn twice_a_robots_mass_through_exp1_with_the_payload_estimated() {
    let scenario = shipped("exp1_heavy");
    assert!(scenario.controller.estimate_payload && scenario.controller.fz_max == ForceBound::Motors);
    let out = carried_scenario(&scenario, 0.0);
    estimate_within(&out, scenario.plant.payload_mass.unwrap());
}

/// exp2 with every plan taking effect 12 ms after its measurement, as through the Go2 runtime (solve
/// median 5.5 ms, p99 11 ms on a 2-core VM): the robots follow the previous plan's stage of the moment
/// until then, and the heavy payload is carried and held as in lockstep (smallest joint margin 0.42 rad,
/// lowest trunk 0.270 m, against 0.43 rad and 0.270 m without the delay, one run each). With footholds led
/// by the reference velocity rather than the measured one, the team came back to its line with its feet
/// 7–10 cm beside its CoMs, stood so at the halt, and tipped over its right feet 4 s into the hold.
#[test]
fn exp2_in_mujoco_with_plans_a_solve_late() {
    carried("exp2", 0.012);
}

/// exp2 with the controllers on the Go2 runtime's estimation (`run --estimate`: leg odometry and the IMU
/// from the bridge's sensor sample, no pose source) instead of MuJoCo's truth: both robots up, no joint
/// near its limit, the team at the goal and holding there; MuJoCo's true margin is breached by no more than
/// the estimate is off (the lockstep loop has no estimation margin). Measured: held from 18.3 s, 5.8 cm from
/// the goal (the odometry's drift), min h −1.1 cm with the estimate up to 6.1 cm off. With the former 40 ms
/// touchdown settle robot 1 fell at 16.7 s, as it did through the runtime.
#[test]
fn exp2_in_mujoco_on_the_runtimes_estimate() {
    let options = LoopOptions {
        estimate: true,
        ..LoopOptions::default()
    };
    let out = run_mujoco(&shipped("exp2"), options, &mut |_, _| {}).unwrap();
    assert_up_and_within_limits(&out, 0.18);
    let sum = &out.summary;
    assert!(sum.reached_goal, "{sum:?}");
    assert!(sum.held_at_s.is_some(), "never held: {sum:?}");
    let off = out
        .steps
        .iter()
        .flat_map(|s| (0..2).map(move |b| (s.x_meas[b][0] - s.x[b][0]).hypot(s.x_meas[b][1] - s.x[b][1])))
        .fold(0.0, max_or_nan);
    let min_h = sum.min_h_m.unwrap();
    println!("exp2 on the estimate: min h {min_h:.3} m, the estimate up to {off:.3} m off");
    assert!(min_h >= -off, "min h {min_h} m, the estimate at most {off} m off");
}

#[test]
fn a_plan_delay_of_a_period_or_more_is_refused() {
    for bad in [1.0 / 60.0, -0.001, f64::NAN] {
        let options = LoopOptions {
            plan_delay: bad,
            ..LoopOptions::default()
        };
        let e = run_mujoco(&shipped("exp1"), options, &mut |_, _| {})
            .err()
            .expect("refused");
        assert!(e.to_string().contains("--plan-delay-ms"), "{e}");
    }
}
