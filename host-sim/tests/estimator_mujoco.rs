//! The state estimator (`tandem_core::control::estimator`) on MuJoCo's data: the in-process closed loop
//! on MuJoCo (controllers on the truth) with the runtime's estimator riding along, fed what the bridge
//! publishes for a Go2 at 500 Hz and the runtime's stance (`tandem_sim::mujoco::odometry`). The estimate
//! does not act on the loop, so what it drifts from MuJoCo's trunk is the estimator's own error.
//!
//! Measured when written (robot 1 / robot 2, horizontal drift of the trunk-origin estimate, least-squares
//! slope): trotting in place 0.043 / 0.044 cm/s with the 40 ms touchdown settle, 3.73 / 3.65 cm/s without
//! it; exp1 walking (0.28 m/s, 0.5–15 s) 0.35 / 0.28 cm/s, over the 25 s 0.28 / 0.23 cm/s (6.2 / 5.1 cm).
//! With the 120 ms settle (the vertical bias below): in place 0.019 / 0.011 cm/s, exp1 walking 0.31 /
//! 0.24 cm/s, over the 25 s 0.24 / 0.19 cm/s (5.1 / 4.0 cm).
//!
//! The vertical velocity: a landing foot sinks into the contact over its first 20 ms and rebounds for the
//! next 100 (its sphere centre rises at 120 mm/s 40–80 ms after touchdown, 47 mm/s at 80–120 ms, exp1 and
//! exp2 alike), which leg odometry counting it as still reads as the base sinking: −42 / −38 mm/s on
//! average walking exp1 (0.5–15 s) with the 40 ms settle, −4 / +3 mm/s with 120 ms. Through `tandem-go2` that bias
//! made exp2's heavy team fall (`run --plant mujoco --estimate` reproduced it in lockstep; the same run
//! with MuJoCo's true vertical velocity in the estimate, or with the 120 ms settle, held at the goal).
//! Before the fix (0.65 × the foot radius as rolling radius, no settle: the runtime's former defaults)
//! the same data drifted 3.4–3.8 cm/s in place, 0.9–1.8 cm/s walking and 2.8 cm/s over exp1 run to
//! 35 s (`--example odometry`). The bounds below are 2–5× what the fix achieves (room for a changed gait
//! or controller moving the touchdowns) and 1.3–18× under what the bias made (the walking bound least:
//! the rolling-radius calibration had hidden most of the bias there).
#![cfg(feature = "mujoco")]

use tandem_core::control::estimator::EstimatorParams;
use tandem_core::robot::RobotDescription;
use tandem_mission::scenario::Scenario;
use tandem_sim::mujoco::odometry::{drift, run};

fn shipped(name: &str) -> Scenario {
    Scenario::read(&tandem_testkit::shipped_scenario(name)).unwrap()
}

/// The runtime's estimator (`tandem-go2`'s defaults: geometric rolling radius, 120 ms touchdown settle).
fn runtime_params() -> EstimatorParams {
    EstimatorParams {
        rolling_radius: RobotDescription::go2().foot_radius,
        ..EstimatorParams::default()
    }
}

/// The same without the touchdown settle: the estimator as it was (the bias this test guards against).
fn unsettled_params() -> EstimatorParams {
    EstimatorParams {
        touchdown_settle: 0.0,
        ..runtime_params()
    }
}

/// Trotting in place for 15 s at the start pose (zero goal distance): the estimate stays with MuJoCo's
/// trunk to within 0.2 cm/s, where counting landing feet as still drifted 3.5 cm/s.
#[test]
fn trotting_in_place_the_estimate_does_not_walk_away() {
    let mut s = shipped("exp1");
    s.goal.payload_xy = s.start.payload_xy;
    // A zero tolerance keeps the team trotting at its goal rather than standing.
    s.goal.tolerance_m = 0.0;
    s.obstacles.clear();
    s.duration_s = 15.0;
    let trace = run(&s, &[runtime_params(), unsettled_params()]).unwrap();
    let (t0, t1) = (s.gait.stand_s, s.duration_s);
    // It does trot in place: the truth stays put.
    let (a, b) = (&trace.samples[0][0], trace.samples[0].last().unwrap());
    for robot in 0..2 {
        let moved =
            (b.truth_p[robot][0] - a.truth_p[robot][0]).hypot(b.truth_p[robot][1] - a.truth_p[robot][1]);
        assert!(moved < 0.1, "robot {} walked {moved} m", robot + 1);
        let (rate, change) = drift(&trace.samples[0], robot, t0, t1);
        let (rate_before, change_before) = drift(&trace.samples[1], robot, t0, t1);
        println!(
            "trot in place, robot {}: drift {:.3} cm/s ({:.1} cm over {:.1} s); without the settle {:.2} cm/s ({:.1} cm)",
            robot + 1,
            100.0 * rate,
            100.0 * change,
            t1 - t0,
            100.0 * rate_before,
            100.0 * change_before
        );
        assert!(rate < 0.002, "robot {}: {rate} m/s", robot + 1);
        assert!(change < 0.03, "robot {}: {change} m", robot + 1);
        // The data do carry the bias: the same feet counted from their first stance sample drift.
        assert!(rate_before > 0.01, "robot {}: {rate_before} m/s", robot + 1);
    }
}

/// exp1 for 25 s: the walk through the obstacles (about 0.28 m/s, the goal reached at about 17 s), then
/// standing on all feet at the goal (held from 18.1 s). Walking the estimate drifts under 0.7 cm/s
/// (0.24–0.35 measured), over the whole run under 0.6 cm/s and 15 cm (0.19–0.27 cm/s, 4.0–5.8 cm measured;
/// 0.23–0.28 cm/s, 5–6 cm when the team still trotted in place at the goal); its vertical velocity is off
/// by under 1 cm/s on average walking, where the 40 ms settle (the rebounding feet counted) was off by
/// more than 2 (module docs).
#[test]
fn a_long_walk_drifts_little() {
    let s = shipped("exp1");
    let short_settle = EstimatorParams {
        touchdown_settle: 0.04,
        ..runtime_params()
    };
    let trace = run(&s, &[runtime_params(), short_settle]).unwrap();
    assert!(trace.run.summary.reached_goal, "{:?}", trace.run.summary);
    let samples = &trace.samples[0];
    let t_end = samples.last().unwrap().t;
    assert!(t_end >= 20.0);
    for robot in 0..2 {
        let walked = samples.last().unwrap().truth_p[robot][0] - samples[0].truth_p[robot][0];
        let (walk_rate, walk_change) = drift(samples, robot, s.gait.stand_s, 15.0);
        let (rate, change) = drift(samples, robot, 0.0, t_end);
        println!(
            "exp1 {t_end:.1} s, robot {} ({walked:.2} m walked): drift walking {:.3} cm/s ({:.1} cm), \
             whole run {:.3} cm/s ({:.1} cm)",
            robot + 1,
            100.0 * walk_rate,
            100.0 * walk_change,
            100.0 * rate,
            100.0 * change
        );
        assert!(walked > 4.5, "robot {}: {walked} m", robot + 1);
        assert!(walk_rate < 0.007, "robot {}: {walk_rate} m/s", robot + 1);
        assert!(rate < 0.006, "robot {}: {rate} m/s", robot + 1);
        assert!(change < 0.15, "robot {}: {change} m", robot + 1);
        let vz_bias = |k: usize| {
            let walking: Vec<_> = trace.samples[k]
                .iter()
                .filter(|x| x.t >= s.gait.stand_s && x.t <= 15.0)
                .collect();
            walking
                .iter()
                .map(|x| x.est_v[robot][2] - x.truth_v[robot][2])
                .sum::<f64>()
                / walking.len() as f64
        };
        let (vz, vz_short) = (vz_bias(0), vz_bias(1));
        println!(
            "exp1 walking, robot {}: mean vertical velocity error {:+.1} mm/s, with the 40 ms settle {:+.1}",
            robot + 1,
            1e3 * vz,
            1e3 * vz_short
        );
        assert!(vz.abs() < 0.01, "robot {}: {vz} m/s", robot + 1);
        assert!(vz_short < -0.02, "robot {}: {vz_short} m/s", robot + 1);
    }
}
