//! The fuzz corpus (`fuzz/corpus/<target>/`) as a regression suite: every committed input through its
//! target's checks (`tandem_fuzz_checks`, the same code the libFuzzer targets run), uninstrumented, in every
//! `cargo test --workspace`. And the corpus's seeds: valid encoded messages of every kind and the shipped
//! scenario, configuration, instance and result files, checked to be the current ones, written by `TANDEM_WRITE_SEEDS=1 cargo test -p tandem-tests --test fuzz_corpus`
//! (then `tools/fuzz.sh --minimize` merges what they reach).

use std::fs;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use tandem_core::control::safety::Fault;
use tandem_core::nmpc::Outcome;
use tandem_core::wbc::JointCommand;
use tandem_core::wire::go2::{LowCmd, LowState};
use tandem_core::wire::link::can::segments;
use tandem_core::wire::link::cobs::{frame, max_framed, MAX_FRAMED};
use tandem_core::wire::link::messages::{
    encode_message, Commands, FaultReport, Hello, Message, Plan, RobotMeasurement, Setup, TeamState,
};
use tandem_core::wire::link::{HEADER, MAX_FRAME, TRAILER};
use tandem_core::wire::pose::{FrameId, Odometry, PoseStamped};
use tandem_core::wire::rpc::{motion_switcher, Request, Response, STATUS_OK};
use tandem_fuzz_checks::{can, TARGETS};
use tandem_linux::config::{Config, Gains, PoseKind, PoseSource, StampClock};
use tandem_mission::instance::{parse_json, InstanceFile, IntegratorFile};
use tandem_mission::scenario::{Body, DenseProducts, Noise, RobotName, Scenario, SolveMode};
use tandem_mission::solution::ResultFile;
use tandem_testkit::{root, shipped_scenario};

fn corpus(target: &str) -> PathBuf {
    root().join("fuzz/corpus").join(target)
}

#[test]
fn every_corpus_input_passes_its_targets_checks() {
    let mut failed = Vec::new();
    for (target, check) in TARGETS {
        let inputs: Vec<PathBuf> = fs::read_dir(corpus(target))
            .unwrap_or_else(|e| panic!("fuzz/corpus/{target}: {e}"))
            .map(|entry| entry.unwrap().path())
            .collect();
        assert!(!inputs.is_empty(), "fuzz/corpus/{target} is empty");
        for input in inputs {
            let bytes = fs::read(&input).unwrap();
            if catch_unwind(AssertUnwindSafe(|| check(&bytes))).is_err() {
                failed.push(input.display().to_string());
            }
        }
    }
    assert!(failed.is_empty(), "inputs that fail their checks: {failed:#?}");
    // No folder of a target that no longer exists.
    for entry in fs::read_dir(root().join("fuzz/corpus")).unwrap() {
        let name = entry.unwrap().file_name();
        assert!(
            TARGETS.iter().any(|(t, _)| name == *t),
            "fuzz/corpus/{name:?} has no fuzz target"
        );
    }
}

/// The seeds of every target, `fuzz/corpus/<target>/seed-<what>`, are the messages as this checkout
/// encodes them and the files it ships: a change of the link's or the wire's format, or of a shipped file,
/// fails here until the seeds are written again, with `TANDEM_WRITE_SEEDS=1` (then `tools/fuzz.sh
/// --minimize` merges what they reach).
#[test]
fn the_corpus_holds_the_current_seeds() {
    let envelopes = envelopes();
    let mut seeds: Vec<(&str, String, Vec<u8>)> = Vec::new();
    let mut stream = vec![0x42, 0x17, 0x00]; // a receiver joining mid-frame
    for (what, envelope) in &envelopes {
        seeds.push(("link_envelope", what.clone(), envelope.clone()));
        seeds.push((
            "link_messages",
            what.clone(),
            envelope[HEADER..envelope.len() - TRAILER].to_vec(),
        ));
        let framed = cobs(envelope);
        if envelope.len() < 512 {
            stream.extend_from_slice(&framed);
        }
        seeds.push(("link_stream", what.clone(), [&[0][..], &framed].concat()));
        let frames: Vec<_> = segments(envelope).unwrap().collect();
        seeds.push((
            "link_can",
            what.clone(),
            can::input(frames.iter().map(|f| (f.id, f.bytes()))),
        ));
    }
    seeds.push(("link_stream", "several".into(), stream));
    // A frame longer than the receiver's buffer, then a hello: refused, and the next one read.
    let (_, hello) = &envelopes[0];
    let overlong = [&[0x55; MAX_FRAMED + 10][..], &[0], &cobs(hello)].concat();
    seeds.push(("link_stream", "overlong".into(), overlong));
    // A message whose frames arrive with one repeated, then again whole, then the next one reordered.
    let (_, state) = envelopes.iter().find(|(what, _)| what == "state").unwrap();
    let f: Vec<_> = segments(state).unwrap().collect();
    let order = [0, 1, 1, 2, 3, 0, 1, 2, 3];
    let faults = can::input(order.iter().map(|&i| (f[i].id, f[i].bytes())));
    seeds.push(("link_can", "state-faults".into(), faults));
    for (target, what, bytes) in dds_samples() {
        seeds.push((target, what.into(), bytes));
    }
    seeds.extend(files());
    let write = std::env::var_os("TANDEM_WRITE_SEEDS").is_some();
    let mut stale = Vec::new();
    for (target, what, bytes) in seeds {
        let path = corpus(target).join(format!("seed-{what}"));
        if write {
            fs::create_dir_all(corpus(target)).unwrap();
            fs::write(&path, bytes).unwrap();
        } else if fs::read(&path).ok().as_deref() != Some(&bytes[..]) {
            stale.push(path.display().to_string());
        }
    }
    assert!(
        stale.is_empty(),
        "seeds missing or from another format (write them with TANDEM_WRITE_SEEDS=1): {stale:#?}"
    );
}

/// One envelope of every message the link carries (the setup from exp1, the plan at full horizon).
fn envelopes() -> Vec<(String, Vec<u8>)> {
    let scenario = Scenario::read(&shipped_scenario("exp1")).unwrap();
    let setup = tandem_mission::setup::Setup::new(&scenario).unwrap();
    let robot = |r: f64| RobotMeasurement {
        x: std::array::from_fn(|i| r + i as f64 * 0.1),
        position_std: 0.004,
        q: std::array::from_fn(|i| -0.5 + i as f64 * 0.01),
        qd: std::array::from_fn(|i| i as f64 * -1e-3),
        feet: [Some([1.0, -0.2, 0.0]), None, None, Some([0.7, 0.1, -0.01])],
    };
    let state = TeamState {
        tick: 300,
        t: 5.0,
        phase: 0.375,
        robots: [robot(0.0), robot(1.0)],
        payload: Some(std::array::from_fn(|i| i as f64)),
    };
    let plan = Plan {
        tick: 77,
        outcome: Outcome::Relaxed,
        iterations: 6,
        relaxed_rows: 2,
        cost: 1.25e6,
        x: std::array::from_fn(|k| {
            std::array::from_fn(|b| std::array::from_fn(|c| (k * 100 + b * 10 + c) as f64))
        }),
        u: std::array::from_fn(|k| {
            std::array::from_fn(|i| std::array::from_fn(|c| (k + i) as f64 - c as f64))
        }),
    };
    let commands = Commands {
        tick: 9,
        robot: 1,
        joints: std::array::from_fn(|j| JointCommand {
            tau_ff: j as f64,
            q_des: -1.2,
            qd_des: 0.0,
            kp: 20.0,
            kd: 1.0,
        }),
    };
    let fault = |tick, robot, fault| FaultReport { tick, robot, fault };
    vec![
        envelope("hello", 0, &Hello::ours()),
        envelope(
            "setup",
            1,
            &Setup {
                planner: setup.planner(),
                options: setup.options(),
            },
        ),
        envelope("state", 2, &state),
        envelope("plan", 3, &plan),
        envelope("commands", 4, &commands),
        envelope("fault-stale", 5, &fault(9, Some(0), Fault::Stale { age: 0.012 })),
        envelope(
            "fault-joint",
            6,
            &fault(10, Some(1), Fault::JointLimit { joint: 11, q: -2.7 }),
        ),
        envelope("fault-stop", 7, &fault(11, None, Fault::Stop)),
    ]
}

fn envelope<M: Message>(what: &str, seq: u16, msg: &M) -> (String, Vec<u8>) {
    let mut out = vec![0; MAX_FRAME];
    let n = encode_message(seq, msg, &mut out).unwrap();
    out.truncate(n);
    (what.into(), out)
}

fn cobs(envelope: &[u8]) -> Vec<u8> {
    let mut out = vec![0; max_framed(envelope.len())];
    let n = frame(envelope, &mut out).unwrap();
    out.truncate(n);
    out
}

/// A sample of every DDS message, by target.
fn dds_samples() -> Vec<(&'static str, &'static str, Vec<u8>)> {
    fn sample(encode: impl Fn(&mut [u8]) -> usize) -> Vec<u8> {
        let mut out = vec![0; 4096];
        let n = encode(&mut out);
        out.truncate(n);
        out
    }
    let mut state = LowState::default();
    state.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
    state.motor_state[5].q = 0.8;
    state.bms_state.current = -2;
    state.set_crc();
    let mut odometry = Odometry::default();
    odometry.header.stamp.sec = 12;
    odometry.header.frame_id = FrameId::try_from("odom").unwrap();
    odometry.child_frame_id = FrameId::try_from("base_link").unwrap();
    odometry.pose.pose.orientation.w = 1.0;
    odometry.pose.covariance[0] = 1e-4;
    let pose = PoseStamped {
        header: odometry.header.clone(),
        pose: odometry.pose.pose,
    };
    let mut request = Request::call(42, motion_switcher::RELEASE_MODE, "{\"name\":\"normal\"}").unwrap();
    request.binary.extend_from_slice(&[1, 2, 3]).unwrap();
    let response = Response::answer(&request, STATUS_OK, "{\"form\":\"0\",\"name\":\"\"}").unwrap();
    vec![
        (
            "dds_go2",
            "lowcmd",
            sample(|o| LowCmd::damping(2.0).encode_sample(o).unwrap()),
        ),
        ("dds_go2", "lowstate", sample(|o| state.encode_sample(o).unwrap())),
        (
            "dds_pose",
            "odometry",
            sample(|o| odometry.encode_sample(o).unwrap()),
        ),
        (
            "dds_pose",
            "pose-stamped",
            sample(|o| pose.encode_sample(o).unwrap()),
        ),
        (
            "dds_rpc",
            "request",
            sample(|o| request.encode_sample(o).unwrap()),
        ),
        (
            "dds_rpc",
            "response",
            sample(|o| response.encode_sample(o).unwrap()),
        ),
    ]
}

/// The shipped text files, by target: every scenario and configuration as it is; instance and result
/// files compact (their pretty-printed text would pass the fuzzer's 12 KiB length limit), an instance
/// with the other integrator, and a result file of the trajectory alone.
fn files() -> Vec<(&'static str, String, Vec<u8>)> {
    let mut seeds = Vec::new();
    for (target, dir) in [
        ("toml_scenario", "host-sim/scenarios"),
        ("toml_config", "host-linux/config"),
    ] {
        for entry in fs::read_dir(root().join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let what = path.file_stem().unwrap().to_string_lossy().into_owned();
                let text = fs::read_to_string(&path).unwrap();
                // Accepted: a seed that is refused reaches little of the parser.
                let accepted = match target {
                    "toml_scenario" => Scenario::parse(&text).map(drop),
                    _ => Config::parse(&text).map(drop),
                };
                accepted.unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
                seeds.push((target, what, text.into_bytes()));
            }
        }
    }
    // Every key, the optional ones included: tokens the fuzzer would not find by itself.
    seeds.push(("toml_scenario", "every-key".into(), every_scenario_key()));
    seeds.push(("toml_config", "every-key".into(), every_config_key()));
    let read = |path: &str| fs::read_to_string(root().join(path)).unwrap();
    let standstill: InstanceFile = parse_json(&read("host-sim/tests/data/standstill.json")).unwrap();
    let mut rk4 = standstill.clone();
    rk4.model.integrator = IntegratorFile::Rk4;
    let random: InstanceFile = parse_json(&read("tests/benches/data/random_000.json")).unwrap();
    let result: ResultFile = parse_json(&read("host-sim/tests/data/standstill.result.json")).unwrap();
    let alone = ResultFile::from_trajectory(&result.to_trajectory().unwrap());
    for instance in [&standstill, &rk4, &random] {
        instance.to_problem().unwrap();
    }
    seeds.extend([
        (
            "json_instance",
            "standstill".into(),
            serde_json::to_vec(&standstill).unwrap(),
        ),
        (
            "json_instance",
            "standstill-rk4".into(),
            serde_json::to_vec(&rk4).unwrap(),
        ),
        (
            "json_instance",
            "random_000".into(),
            serde_json::to_vec(&random).unwrap(),
        ),
        (
            "json_result",
            "standstill".into(),
            serde_json::to_vec(&result).unwrap(),
        ),
        (
            "json_result",
            "trajectory".into(),
            serde_json::to_vec(&alone).unwrap(),
        ),
    ]);
    seeds
}

/// exp3 (obstacles, pushes) with every optional key of a scenario given and every enumeration's other
/// value, written out.
fn every_scenario_key() -> Vec<u8> {
    let mut s = Scenario::read(&shipped_scenario("exp3")).unwrap();
    s.robot = RobotName::Go1;
    s.measure_payload = true;
    let c = &mut s.controller;
    c.payload_inertia = Some([0.06, 0.3, 0.32]);
    c.mode = SolveMode::Rti;
    c.rti_steps = 2;
    c.dense_products = DenseProducts::Portable;
    c.estimate_payload = true;
    c.payload_mass_bounds = [2.0, 25.0];
    let p = &mut s.plant;
    p.payload_inertia = Some([0.1, 0.6, 0.7]);
    p.payload_mounts = Some([[0.45, 0.0, 0.0], [-0.45, 0.0, 0.0]]);
    p.robot_mount = Some([0.0, 0.0, 0.12]);
    p.dt = Some(5e-4);
    p.grf_lag_s = 0.01;
    p.grf_delay_s = 0.005;
    p.noise = Noise {
        position_m: 0.001,
        angle_rad: 0.002,
        velocity_mps: 0.01,
        rate_radps: 0.02,
    };
    s.pushes[1].body = Body::Payload;
    let text = toml::to_string(&s).unwrap();
    Scenario::parse(&text).unwrap();
    text.into_bytes()
}

/// host-linux/config/sim.toml with every optional key of a configuration given, robot 1's pose source a
/// `pose_stamped` one.
fn every_config_key() -> Vec<u8> {
    let text = fs::read_to_string(root().join("host-linux/config/sim.toml")).unwrap();
    let mut c = Config::parse(&text).unwrap();
    let r = &mut c.robot[0];
    r.rolling_radius_m = Some(0.022);
    r.touchdown_settle_s = Some(0.12);
    r.pose = Some(PoseSource {
        topic: "rt/mocap/pose".into(),
        kind: PoseKind::PoseStamped,
        frame_origin_m: [1.0, 2.0, 0.0],
        frame_yaw_rad: 0.5,
        tracked_point_m: [0.2, 0.0, 0.1],
        position_std_m: Some(0.01),
        heading_std_rad: Some(0.02),
        stamp_clock: StampClock::Realtime,
        timeout_s: 0.5,
    });
    r.gains = Gains {
        kp_com: Some([100.0, 100.0, 200.0]),
        kd_com: Some([20.0, 20.0, 30.0]),
        kp_rot: Some([300.0, 300.0, 200.0]),
        kd_rot: Some([30.0, 30.0, 22.5]),
        kp_swing: Some(400.0),
        kd_swing: Some(40.0),
        kd_stance: Some(0.5),
        kp_swing_joint: Some(10.0),
        kd_swing_joint: Some(1.0),
    };
    let text = toml::to_string(&c).unwrap();
    Config::parse(&text).unwrap();
    text.into_bytes()
}
