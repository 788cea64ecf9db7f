//! The shipped scenarios in closed loop (SRB plant, NMPC at 60 Hz), and scenario files that must be refused
//! or flagged. Full durations: the runs take a few seconds each in the optimized test profile.

use tandem_core::math::max_or_nan;
use tandem_mission::scenario::{Scenario, SolveMode};
use tandem_sim::record::StepRecord;
use tandem_sim::run::{run, ControllerKind, RunOutput, Summary};

fn shipped(name: &str) -> Scenario {
    Scenario::read(&tandem_testkit::shipped_scenario(name)).unwrap()
}

fn simulate(s: &Scenario) -> RunOutput {
    run(s, &ControllerKind::InProcess, &mut |_, _| {}).unwrap()
}

fn report(s: &Summary) -> String {
    format!(
        "{}: reached {} (final distance {:.4} m), min h {:?} m, h < 0 for {:.3} s (longest {:.3} s), \
         statuses {:?}, relaxed {}, mount error {:.2e} m, solve median {:.2} ms",
        s.scenario,
        s.reached_goal,
        s.final_distance_to_goal_m,
        s.min_h_m,
        s.time_h_negative_s,
        s.longest_h_negative_s,
        s.status_counts,
        s.relaxed_steps,
        s.max_mount_error_m,
        s.solve_ms.median
    )
}

/// The team reaches the goal and no body ever enters a margin; then it stands holding the payload there.
fn assert_safe_and_at_goal(scenario: &Scenario) -> RunOutput {
    let out = simulate(scenario);
    let s = &out.summary;
    println!("{}", report(s));
    assert!(s.reached_goal, "{}", report(s));
    assert!(s.min_h_m.unwrap() >= 0.0, "{}", report(s));
    assert_eq!(s.time_h_negative_s, 0.0);
    // The plant's constraint forces hold the mounts (before projection) to well under a micrometre.
    assert!(s.max_mount_error_m < 1e-6, "{}", report(s));
    assert_eq!(s.fallback_steps, 0, "{}", report(s));
    let held = held(&out);
    // Standing on all eight feet, within the goal tolerance, and at rest within 2 s (exp2–exp4b: under
    // 2 mm/s by then).
    let tolerance = scenario.goal.tolerance_m;
    assert!(held.iter().all(|st| st.contact.iter().flatten().all(|&c| c)));
    let goal = scenario.goal.payload_xy;
    assert!(
        held.iter().all(|st| distance(st, goal) < tolerance),
        "{}",
        report(s)
    );
    let settled = held.iter().filter(|st| st.t >= held[0].t + 2.0);
    assert!(settled.clone().all(|st| speed(st) < 0.005), "{}", report(s));
    assert!(s.final_distance_to_goal_m < tolerance);
    out
}

/// The steps from the hold on (the team standing on all feet at the goal); asserts that there are some.
fn held(out: &RunOutput) -> Vec<&StepRecord> {
    let at = out.summary.held_at_s.expect("the team never held at the goal");
    let held: Vec<_> = out.steps.iter().filter(|st| st.t >= at - 1e-9).collect();
    assert!(!held.is_empty());
    held
}

/// The payload's planar distance from `goal` and its planar speed.
fn distance(st: &StepRecord, goal: [f64; 2]) -> f64 {
    (st.x[2][0] - goal[0]).hypot(st.x[2][1] - goal[1])
}

fn speed(st: &StepRecord) -> f64 {
    st.x[2][6].hypot(st.x[2][7])
}

/// exp1 stops at its goal: the payload within 5 cm from 17.00 s, the reference there, the trot halted
/// where the swinging pair lands at 17.30 s. Held, the payload stays within 7.3 mm of the goal, its speed
/// under 3.9 cm/s and under 0.72 mm/s 2 s later, and it ends 0.2 mm away (measured). With footholds led by
/// the reference velocity instead of the measured one (before the full-order plant showed that feet so
/// placed lag a team moving across its line) it stopped closer: 3.1 mm, 1.6 cm/s, 0.23 mm/s.
#[test]
fn exp1_nominal_payload_is_safe_and_reaches_the_goal() {
    let out = assert_safe_and_at_goal(&shipped("exp1"));
    let at = out.summary.held_at_s.unwrap();
    assert!((17.0..17.5).contains(&at), "held at {at} s");
    let held = held(&out);
    assert!(held.iter().all(|st| distance(st, [5.0, 0.0]) < 0.008));
    assert!(held.iter().all(|st| speed(st) < 0.045));
    assert!(held
        .iter()
        .filter(|st| st.t >= at + 2.0)
        .all(|st| speed(st) < 0.001));
    assert!(out.summary.final_distance_to_goal_m < 0.0005);
    // Trotting until then: two feet down per robot at every tick of the last second before the hold.
    let mut walking = out.steps.iter().filter(|st| st.t >= at - 1.0 && st.t < at - 1e-9);
    assert!(walking.clone().count() >= 59);
    assert!(walking.all(|st| st.contact.iter().all(|c| c.iter().filter(|&&d| d).count() == 2)));
}

#[test]
fn exp2_heavy_unmodelled_payload_is_safe_and_reaches_the_goal() {
    assert_safe_and_at_goal(&shipped("exp2"));
}

#[test]
fn exp4a_layout_is_safe_and_reaches_the_goal() {
    assert_safe_and_at_goal(&shipped("exp4a"));
}

#[test]
fn exp4b_layout_is_safe_and_reaches_the_goal() {
    assert_safe_and_at_goal(&shipped("exp4b"));
}

/// The layouts make the team weave: a straight run along the line would cut into some margin, and the
/// team's path leaves the line by more than the slack that margin allows.
#[test]
fn layouts_force_the_team_off_the_straight_line() {
    for name in ["exp1", "exp2", "exp4a", "exp4b"] {
        let s = shipped(name);
        let (a, b) = (s.start.payload_xy, s.goal.payload_xy);
        let len = tandem_mission::scenario::dist(a, b);
        let dir = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let off_line = |p: [f64; 2]| ((p[0] - a[0]) * dir[1] - (p[1] - a[1]) * dir[0]).abs();
        let cut = s.obstacles.iter().filter(|o| off_line(o.xy) < s.d_thr).count();
        assert!(
            cut >= 2,
            "{name}: only {cut} obstacles cut into a straight path's margins"
        );
    }
}

/// Whole ticks in a duration of the summary (which counts ticks of `ts`).
fn ticks(duration_s: f64, ts: f64) -> u64 {
    (duration_s / ts).round() as u64
}

/// Pushes on robot 2 may breach a margin briefly and shallowly, and the team still arrives. Measured (and
/// README, Results: −0.0010 m, 0.12 / 0.12 s, 0.0027 m): min h −1.03 mm, h < 0 for 7 ticks (0.117 s) in
/// one stretch, 2.75 mm from the goal at the end. The run is deterministic (exp3 has no sensor noise;
/// `max_iter` caps the solves, no wall-clock budget) and converged solves wash out rounding: the portable
/// dense products (the aarch64 and Cortex-M arithmetic) give the same figures as AVX2 + FMA to 1 µm and
/// the same ticks. So the margins are small: half the breach's depth (min h above −1.5 mm), two ticks
/// (at most 9 below zero), 1.25 mm of final distance (under 4 mm). A controller change that deepens the
/// breach by half or keeps a body in a margin two ticks longer fails here (the bounds were −5 cm and
/// 0.5 s, 50 and 4 times the figures).
#[test]
fn exp3_pushes_breach_briefly_and_the_team_still_arrives() {
    let out = simulate(&shipped("exp3"));
    let s = &out.summary;
    let ts = out.header.ts;
    println!("{}", report(s));
    assert!(s.reached_goal, "{}", report(s));
    assert!(s.final_distance_to_goal_m < 0.004, "{}", report(s));
    assert!(s.min_h_m.unwrap() > -0.0015, "{}", report(s));
    assert!(ticks(s.longest_h_negative_s, ts) <= 9, "{}", report(s));
    assert!(ticks(s.time_h_negative_s, ts) <= 9, "{}", report(s));
    // The pushes do disturb: robot 2 gets closer to the margin than it does without them (exp2).
    let calm = simulate(&shipped("exp2")).summary;
    assert!(s.min_h_per_body.robot2.unwrap() < calm.min_h_per_body.robot2.unwrap());
}

/// `[controller] mode = "rti"`: after the first tick (converged from a cold start), one interior-point step
/// per tick from the shifted plan; the layouts without pushes stay as safe and arrive as with converged
/// solves (under exp3's pushes one step a tick is not enough: two are, below).
#[test]
fn real_time_iteration_is_safe_and_reaches_the_goal_without_pushes() {
    for name in ["exp1", "exp2", "exp4a", "exp4b"] {
        let mut scenario = shipped(name);
        scenario.controller.mode = SolveMode::Rti;
        let out = assert_safe_and_at_goal(&scenario);
        assert!(out.steps[0].iterations > 1, "{name}: the first tick iterates");
        assert!(
            out.steps[1..].iter().all(|st| st.iterations <= 1),
            "{name}: one step per tick after it"
        );
    }
}

/// exp3's pushes with two real-time-iteration steps per tick breach a margin a few millimetres deep for
/// at most 0.35 s, within the pushes' criterion of 0.5 s (README: one step a tick stays in for 0.62 s),
/// and arrive. Deterministic as exp3 is, but two steps a tick do not wash out rounding as converged
/// solves do: the dense products' two paths part here, AVX2 + FMA min h −2.86 mm for 12 ticks (0.200 s),
/// the portable path −3.73 mm for 15 ticks (0.250 s), each in one stretch; README (Performance, an
/// earlier build) −5.3 mm for 0.30 s. The bounds are the README's figures plus the two paths' spread
/// (0.9 mm, 3 ticks) rounded up: min h above −6.5 mm, at most 21 ticks (0.35 s) below zero.
#[test]
fn real_time_iteration_with_two_steps_rides_out_the_pushes() {
    let mut scenario = shipped("exp3");
    scenario.controller.mode = SolveMode::Rti;
    scenario.controller.rti_steps = 2;
    let out = simulate(&scenario);
    let s = &out.summary;
    let ts = out.header.ts;
    println!("{}", report(s));
    assert!(s.reached_goal, "{}", report(s));
    assert!(s.min_h_m.unwrap() > -0.0065, "{}", report(s));
    assert!(ticks(s.longest_h_negative_s, ts) <= 21, "{}", report(s));
    assert!(ticks(s.time_h_negative_s, ts) <= 21, "{}", report(s));
    assert!(out.steps[1..].iter().all(|st| st.iterations <= 2));
}

/// A run is a function of its scenario file: the same file and seed give the same summary (except the
/// wall-clock fields) and the same log (except solve times), with sensor noise and a GRF lag switched on.
#[test]
fn same_scenario_and_seed_give_identical_results() {
    let mut s = shipped("exp1");
    s.duration_s = 6.0;
    s.plant.noise.position_m = 0.002;
    s.plant.noise.velocity_mps = 0.01;
    s.plant.grf_lag_s = 0.01;
    let strip = |mut o: RunOutput| {
        o.summary.solve_ms = Default::default();
        o.summary.realtime_factor = 0.0;
        for step in &mut o.steps {
            step.solve_ms = 0.0;
        }
        (o.summary, o.steps)
    };
    let a = strip(simulate(&s));
    let b = strip(simulate(&s));
    assert_eq!(a.0, b.0);
    assert!(a.1 == b.1, "per-tick logs differ");
    // And the seed matters: another seed moves the noisy run.
    s.seed += 1;
    let c = strip(simulate(&s));
    assert_ne!(a.1[100].x_meas, c.1[100].x_meas);
}

fn parse_error(text: &str) -> String {
    format!("{:#}", Scenario::parse(text).unwrap_err())
}

const MINIMAL: &str = r#"
name = "bad"
duration_s = 20.0
v_des = 0.3
d_thr = 0.5
start = { payload_xy = [0.0, 0.0] }
goal = { payload_xy = [4.0, 0.0] }
"#;

#[test]
fn bad_scenario_files_name_the_problem() {
    Scenario::parse(MINIMAL).unwrap();
    let e = parse_error(&format!(
        "{MINIMAL}[[pushes]]\nt0 = 1.0\nt1 = 1.2\nbody = \"robot3\"\nforce = [0.0, 1.0, 0.0]\n"
    ));
    assert!(e.contains("pushes[0].body") && e.contains("robot3"), "{e}");
    let e = parse_error(&format!("{MINIMAL}[plant]\npayload_mass = -3.0\n"));
    assert!(e.contains("plant.payload_mass") && e.contains("positive"), "{e}");
    let e = parse_error(&format!("{MINIMAL}[controller]\npayload_mas = 5.0\n"));
    assert!(e.contains("payload_mas"), "{e}");
    let e = parse_error(&format!("{MINIMAL}[controller]\nmode = \"fast\"\n"));
    assert!(e.contains("controller.mode") && e.contains("fast"), "{e}");
    for steps in [0, 11] {
        let e = parse_error(&format!(
            "{MINIMAL}[controller]\nmode = \"rti\"\nrti_steps = {steps}\n"
        ));
        assert!(
            e.contains("controller.rti_steps") && e.contains("from 1 to"),
            "{e}"
        );
    }
    let e = parse_error(&format!("{MINIMAL}[controller]\nrti_steps = 2\n"));
    assert!(
        e.contains("controller.rti_steps") && e.contains("only with"),
        "{e}"
    );
    // The goal lies within the margin of an obstacle: no run can end safely.
    let e = parse_error(&format!("{MINIMAL}[[obstacles]]\nxy = [4.2, 0.3]\n"));
    assert!(e.contains("goal.payload_xy") && e.contains("obstacles[0]"), "{e}");
    // Too short to get there at v_des.
    let e = parse_error(&MINIMAL.replace("duration_s = 20.0", "duration_s = 5.0"));
    assert!(e.contains("duration_s") && e.contains("too short"), "{e}");
    let e = parse_error(&format!("{MINIMAL}[plant]\ndt = 0.01\n"));
    assert!(e.contains("plant.dt"), "{e}");
    assert_eq!(Scenario::parse(MINIMAL).unwrap().goal.tolerance_m, 0.05);
    let e = parse_error(&MINIMAL.replace("[4.0, 0.0] }", "[4.0, 0.0], tolerance_m = -0.1 }"));
    assert!(e.contains("goal.tolerance_m") && e.contains("-0.1"), "{e}");
    let many: String = (0..17)
        .map(|i| format!("[[obstacles]]\nxy = [{}.0, 5.0]\n", i))
        .collect();
    let e = parse_error(&format!("{MINIMAL}{many}"));
    assert!(e.contains("at most 16"), "{e}");
}

#[test]
fn a_start_inside_an_obstacle_is_refused() {
    // Robot 1 stands at (0.5, 0): inside this obstacle of radius 0.1.
    let s = Scenario::parse(&format!("{MINIMAL}[[obstacles]]\nxy = [0.55, 0.0]\n")).unwrap();
    let e = format!(
        "{:#}",
        run(&s, &ControllerKind::InProcess, &mut |_, _| {})
            .err()
            .expect("refused")
    );
    assert!(
        e.contains("robot1") && e.contains("obstacles[0]") && e.contains("inside the obstacle"),
        "{e}"
    );
}

/// A start inside a margin (but not inside the obstacle) runs, and the summary says so.
#[test]
fn a_start_inside_a_margin_runs_and_is_reported() {
    let text = format!("{MINIMAL}[[obstacles]]\nxy = [0.5, 0.35]\n")
        .replace("duration_s = 20.0", "duration_s = 14.0");
    let mut s = Scenario::parse(&text).unwrap();
    s.duration_s = 3.0;
    let out = simulate(&s);
    let sum = &out.summary;
    println!("{}", report(sum));
    assert!(
        sum.start_inside_margin
            .iter()
            .any(|m| m.starts_with("robot1 vs obstacles[0]")),
        "{sum:?}"
    );
    assert!(sum.min_h_m.unwrap() < 0.0);
    // The team gets out of the margin rather than staying in it.
    let last = out.steps.last().unwrap();
    assert!(last.h.iter().flatten().all(|h| *h >= 0.0), "{:?}", last.h);
}

/// The NMPC sees the payload the robots imply: reconstructed from their states it matches the plant's own
/// payload (the mounts hold, no noise); with `measure_payload` it is the plant's state itself.
#[test]
fn the_payload_handed_to_the_nmpc_is_reconstructed_or_measured() {
    let mut s = shipped("exp1");
    s.duration_s = 3.0;
    for measure in [false, true] {
        s.measure_payload = measure;
        let out = simulate(&s);
        let worst = out
            .steps
            .iter()
            .flat_map(|st| (0..12).map(move |c| (st.x_meas[2][c] - st.x[2][c]).abs()))
            .fold(0.0, max_or_nan);
        if measure {
            assert_eq!(worst, 0.0);
        } else {
            assert!(worst < 1e-9, "reconstruction off by {worst}");
        }
        // The robots' states are handed over as they are.
        assert!(out.steps.iter().all(|st| st.x_meas[..2] == st.x[..2]));
    }
}

/// The payload estimator in closed loop (`[controller] estimate_payload`): exp2's layout with a 15 kg payload
/// the controller believes is 5 kg, and sensor noise on the robots' states. The estimate the NMPC works with
/// comes within 10 % of the truth in under 3 s of walking and stays; the run is safe and reaches the goal.
#[test]
fn the_payload_estimate_converges_in_under_three_seconds_of_walking() {
    let mut s = shipped("exp2");
    s.plant.payload_mass = Some(15.0);
    s.plant.noise.position_m = 0.001;
    s.plant.noise.angle_rad = 0.002;
    s.plant.noise.velocity_mps = 0.01;
    s.plant.noise.rate_radps = 0.02;
    s.controller.estimate_payload = true;
    // Safe and at the goal (with the noise the team does not come to rest at the hold as the noise-free
    // runs of `assert_safe_and_at_goal` do).
    let out = simulate(&s);
    let sum = &out.summary;
    println!("{}", report(sum));
    assert!(sum.reached_goal && sum.min_h_m.unwrap() >= 0.0, "{}", report(sum));
    assert_eq!(sum.time_h_negative_s, 0.0);
    let e = sum
        .payload_estimate
        .clone()
        .expect("the summary's payload estimate");
    println!("{e:?}");
    let walking = e.time_to_within_10pct_s.expect("within 10 % to the end") - s.gait.stand_s;
    assert!(walking < 3.0, "{walking} s of walking: {e:?}");
    assert!((e.final_mass_kg - 15.0).abs() < 0.02 * 15.0, "{e:?}");
    assert!(e.final_com_offset_m.abs() < 0.01, "{e:?}");
    assert_eq!(e.true_mass_kg, 15.0);
    assert!(out.steps.iter().all(|st| st.payload_estimate.is_some()));
}
