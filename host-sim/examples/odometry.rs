//! Leg odometry against MuJoCo's truth (`host-sim/src/mujoco/odometry.rs`): runs a scenario in-process on
//! MuJoCo with estimators riding along and prints their drift and what the stance feet do.
//!
//!     cargo run --release -p tandem-sim --features mujoco --example odometry -- SCENARIO.toml [in-place] [DURATION]
use std::path::Path;
use tandem_core::control::estimator::EstimatorParams;
use tandem_mission::scenario::Scenario;
use tandem_sim::mujoco::odometry::{drift, drift_xy, run};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let mut s = Scenario::read(Path::new(&args[1]))?;
    if args.iter().any(|a| a == "in-place") {
        s.goal.payload_xy = s.start.payload_xy;
        // Trotting in place: a zero tolerance keeps the team from standing at its goal.
        s.goal.tolerance_m = 0.0;
        s.obstacles.clear();
    }
    if let Some(d) = args.get(3).and_then(|d| d.parse().ok()) {
        s.duration_s = d;
    }
    let r = 0.022;
    let mut variants: Vec<(String, EstimatorParams)> = Vec::new();
    for rr in [0.0, 0.65 * r, r] {
        for settle in [0.0, 0.04, 0.08, 0.12] {
            variants.push((
                format!("rolling {rr:.4} settle {settle:.2}"),
                EstimatorParams {
                    rolling_radius: rr,
                    touchdown_settle: settle,
                    ..EstimatorParams::default()
                },
            ));
        }
    }
    let params: Vec<_> = variants.iter().map(|v| v.1).collect();
    let trace = run(&s, &params)?;
    let t_end = trace.samples[0].last().unwrap().t;
    let xs: Vec<String> = (0..)
        .map(|w| 5.0 * w as f64)
        .take_while(|t0| *t0 <= t_end)
        .map(|t0| {
            let s = trace.samples[0].iter().find(|s| s.t >= t0).unwrap();
            format!("{:.2}", s.truth_p[0][0])
        })
        .collect();
    println!("robot 1 true x every 5 s: {}", xs.join(" "));
    let stand = s.gait.stand_s;
    for (k, (name, _)) in variants.iter().enumerate() {
        for robot in 0..2 {
            let (rate_all, ch_all) = drift(&trace.samples[k], robot, 0.0, t_end);
            let (rate_gait, ch_gait) = drift(&trace.samples[k], robot, stand, t_end);
            let windows: Vec<String> = (0..)
                .map(|w| 5.0 * w as f64)
                .take_while(|t0| *t0 < t_end - 1.0)
                .map(|t0| {
                    let (rate, _) = drift_xy(&trace.samples[k], robot, t0, t0 + 5.0);
                    format!("{:+.2}", 100.0 * rate[0])
                })
                .collect();
            println!(
                "{name} robot {}: x drift cm/s per 5 s window {}",
                robot + 1,
                windows.join(" ")
            );
            let walking: Vec<_> = trace.samples[k].iter().filter(|s| s.t >= stand).collect();
            let vz_bias = walking
                .iter()
                .map(|s| s.est_v[robot][2] - s.truth_v[robot][2])
                .sum::<f64>()
                / walking.len() as f64;
            println!(
                "{name} robot {}: vertical velocity error, mean after stand {:+.1} mm/s",
                robot + 1,
                1e3 * vz_bias
            );
            let last = trace.samples[k].last().unwrap();
            let e: Vec<f64> = (0..3)
                .map(|c| last.est_p[robot][c] - last.truth_p[robot][c])
                .collect();
            println!(
                "{name} robot {}: drift {:.2} cm/s ({:.1} cm) whole, {:.2} cm/s ({:.1} cm) after stand; final err ({:.3},{:.3},{:.3}) m",
                robot + 1,
                100.0 * rate_all,
                100.0 * ch_all,
                100.0 * rate_gait,
                100.0 * ch_gait,
                e[0], e[1], e[2]
            );
        }
    }
    // The stance feet: mean centre velocity, rolling prediction, by time since touchdown.
    let bins = [0.0, 0.01, 0.02, 0.04, 0.08, 0.12, 0.16, 0.2, 0.3, 10.0];
    println!("since-touchdown bin: n, mean centre v (x,y,z) mm/s, rolling v x mm/s, base v x mm/s, Fz");
    for w in bins.windows(2) {
        let f: Vec<_> = trace
            .feet
            .iter()
            .filter(|f| f.t >= stand && f.since_touchdown >= w[0] && f.since_touchdown < w[1])
            .collect();
        if f.is_empty() {
            continue;
        }
        let n = f.len() as f64;
        let m =
            |g: &dyn Fn(&&tandem_sim::mujoco::odometry::FootSample) -> f64| f.iter().map(g).sum::<f64>() / n;
        println!(
            "[{:.2},{:.2}) n {} centre ({:.1},{:.1},{:.1}) rolling {:.1} base {:.1} Fz {:.0}",
            w[0],
            w[1],
            f.len(),
            1e3 * m(&|f| f.centre_v[0]),
            1e3 * m(&|f| f.centre_v[1]),
            1e3 * m(&|f| f.centre_v[2]),
            1e3 * m(&|f| f.rolling_v[0]),
            1e3 * m(&|f| f.base_v[0]),
            m(&|f| f.force_z)
        );
    }
    let f: Vec<_> = trace.feet.iter().filter(|f| f.t >= stand).collect();
    let n = f.len() as f64;
    println!(
        "all stance after stand: n {} centre x {:.2} mm/s rolling x {:.2} mm/s slip x {:.2} mm/s; base x {:.1}",
        f.len(),
        1e3 * f.iter().map(|f| f.centre_v[0]).sum::<f64>() / n,
        1e3 * f.iter().map(|f| f.rolling_v[0]).sum::<f64>() / n,
        1e3 * f.iter().map(|f| f.centre_v[0] - f.rolling_v[0]).sum::<f64>() / n,
        1e3 * f.iter().map(|f| f.base_v[0]).sum::<f64>() / n,
    );
    Ok(())
}
