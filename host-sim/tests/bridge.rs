//! `tandem-sim bridge` from the outside, as a controller sees it: the binary is spawned on two unusual DDS
//! domains over loopback, and this process opens a `ControllerLink` per domain, reads the robots'
//! `LowState`s and sends `LowCmd`s. Checks use the programs' own clocks (ticks, simulated times in the
//! bridge's log), never wall-clock deadlines: this machine freezes processes for up to ~150 ms.
#![cfg(feature = "mujoco")]

use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use tandem_core::control::health::tilt;
use tandem_core::robot::{RobotDescription, LEGS};
use tandem_core::wire::go2::{LowCmd, LowState, Remote, HEAD, LEVEL_LOW};
use tandem_core::wire::pose::PoseSample;
use tandem_dds::pose::{PoseKind, PoseReader, ROBOT_ODOM_TOPIC};
use tandem_dds::{monotonic_ns, participant, ControllerLink};
use tandem_sim::mujoco::bridge::{
    BridgeSummary, EndedBy, FAULT_BATTERY_PERCENT, FAULT_MOTOR_ERROR, FAULT_TEMPERATURE_C, FAULT_TILT_RAD,
    LYING_Q, MOTOR_TEMPERATURE_C,
};

/// Only a guard against a hung bridge, far beyond any run here.
const HANG_GUARD: Duration = Duration::from_secs(120);

/// The spawned bridge, killed if a test fails before it ends.
struct Bridge(Option<Child>);

impl Bridge {
    fn spawn(args: &[&str]) -> Bridge {
        Self::spawn_scenario(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/exp1.toml"),
            args,
        )
    }

    fn spawn_scenario(scenario: &Path, args: &[&str]) -> Bridge {
        let child = Command::new(env!("CARGO_BIN_EXE_tandem-sim"))
            .arg("bridge")
            .arg(scenario)
            .args(args)
            .arg("--quiet")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn tandem-sim bridge");
        Bridge(Some(child))
    }

    fn running(&mut self) -> bool {
        let child = self.0.as_mut().expect("bridge child");
        child.try_wait().expect("wait for the bridge").is_none()
    }

    fn id(&self) -> u32 {
        self.0.as_ref().expect("bridge child").id()
    }

    /// Waits for the bridge, checks that it succeeded, and reads its log in `out`.
    fn finish(self, out: &Path) -> (Vec<Value>, BridgeSummary) {
        let output = self.output();
        assert!(
            output.status.success(),
            "bridge failed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        read_log(out)
    }

    fn output(mut self) -> Output {
        self.0
            .take()
            .expect("bridge child")
            .wait_with_output()
            .expect("bridge output")
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A damper: kp 0, kd 2, tau 0, `dq = 0`.
fn damping() -> LowCmd {
    LowCmd::damping(2.0)
}

fn home() -> [f64; 12] {
    let d = RobotDescription::go2();
    let mut q = [0.0; 12];
    for leg in LEGS {
        for j in 0..3 {
            q[leg.motor_index(j)] = d.home.q[leg.index()][j];
        }
    }
    q
}

fn read_log(dir: &Path) -> (Vec<Value>, BridgeSummary) {
    let text = std::fs::read_to_string(dir.join("bridge.jsonl")).expect("bridge.jsonl");
    let lines = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    let summary = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary"))
        .expect("summary.json as BridgeSummary");
    (lines, summary)
}

fn events<'a>(lines: &'a [Value], kind: &'a str) -> impl Iterator<Item = &'a Value> + 'a {
    lines.iter().filter(move |l| l["event"] == kind)
}

/// States arrive at 500 Hz of simulated time: ticks (ms) rising by 2, few lost.
fn assert_rate(states: &[LowState], robot: usize) {
    let ticks: Vec<u32> = states.iter().map(|s| s.tick).collect();
    let mut diffs: Vec<u32> = ticks.windows(2).map(|w| w[1].wrapping_sub(w[0])).collect();
    assert!(
        diffs.iter().all(|&d| d > 0 && d % 2 == 0 && d < 1000),
        "robot {robot}: ticks not rising by multiples of 2 ms: {diffs:?}"
    );
    diffs.sort_unstable();
    assert_eq!(diffs[diffs.len() / 2], 2, "robot {robot}: median tick step");
    let span = (ticks[ticks.len() - 1] - ticks[0]) / 2 + 1;
    assert!(
        states.len() as f64 >= 0.8 * span as f64,
        "robot {robot}: {} states over {span} publications",
        states.len()
    );
}

#[test]
fn released_robots_publish_states_and_sink_under_damping() {
    let dir = tempfile::tempdir().unwrap();
    let out: PathBuf = dir.path().join("bridge");
    let parts = [61, 62].map(|d| participant(d, Ipv4Addr::LOCALHOST).unwrap());
    let mut links = parts.each_ref().map(|p| ControllerLink::on(p).unwrap());
    let mut bridge = Bridge::spawn(&[
        "--released",
        "--start",
        "standing",
        "--duration",
        "3",
        "--domains",
        "61,62",
        "--out",
        out.to_str().unwrap(),
    ]);

    // Standing first (released robots stand until their first command); then every state is answered
    // with a damping command, as a controller at 500 Hz would, until the bridge ends.
    let cmd = damping();
    let mut states: [Vec<LowState>; 2] = Default::default();
    let mut sent = [0u64; 2];
    let mut commanding = false;
    let start = Instant::now();
    loop {
        let running = bridge.running();
        for i in 0..2 {
            while let Some(s) = links[i].try_take().unwrap() {
                if commanding {
                    links[i].write(cmd).unwrap();
                    sent[i] += 1;
                }
                states[i].push(s);
            }
        }
        commanding |= states.iter().all(|v| v.last().is_some_and(|s| s.tick >= 1000));
        if !running {
            break;
        }
        assert!(start.elapsed() < HANG_GUARD, "the bridge hangs");
        std::thread::sleep(Duration::from_millis(1));
    }
    let (lines, summary) = bridge.finish(&out);
    assert_eq!(summary.ended_by, EndedBy::Duration);
    assert!((summary.duration_s - 3.0).abs() < 1e-9);
    assert_eq!(events(&lines, "release").count(), 2);

    let home = home();
    for i in 0..2 {
        let robot = i + 1;
        let st = &states[i];
        assert!(!st.is_empty(), "robot {robot}: no LowState received");
        assert!(st
            .iter()
            .all(|s| s.crc_ok() && s.head == HEAD && s.level_flag == LEVEL_LOW));
        assert_rate(st, robot);
        for s in st {
            let q = s.imu_state.quaternion.map(f64::from);
            let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-5, "robot {robot}: quaternion norm {norm}");
        }
        let r = &summary.robots[i];
        let first_cmd = r.first_command_t.expect("commands received");
        let standing: Vec<&LowState> = st
            .iter()
            .filter(|s| f64::from(s.tick) < first_cmd * 1e3)
            .collect();
        assert!(
            standing[0].tick < 1000,
            "robot {robot}: first state only at tick {}",
            standing[0].tick
        );
        // The sport-mode stand-in is a bare PD: it sags by about 0.1 rad.
        for s in &standing {
            for j in 0..12 {
                let e = f64::from(s.motor_state[j].q) - home[j];
                assert!(
                    e.abs() < 0.25,
                    "robot {robot} tick {}: motor {j} {e:+.3} rad off home",
                    s.tick
                );
            }
        }
        let settled: Vec<&&LowState> = standing.iter().filter(|s| s.tick >= 500).collect();
        assert!(
            settled.len() > 100,
            "robot {robot}: {} standing states",
            settled.len()
        );
        let mean = |k: usize| {
            settled
                .iter()
                .map(|s| f64::from(s.imu_state.accelerometer[k]))
                .sum::<f64>()
                / settled.len() as f64
        };
        assert!(
            (mean(2) - 9.81).abs() < 0.2,
            "robot {robot}: accelerometer z {}",
            mean(2)
        );
        assert!(mean(0).abs() < 0.3 && mean(1).abs() < 0.3);

        // Every command arrived as a valid damper, was applied, and the motors follow τ = −kd q̇.
        let cmds: Vec<&Value> = events(&lines, "command")
            .filter(|c| c["robot"] == robot)
            .collect();
        assert_eq!(cmds.len() as u64, r.commands_received);
        assert!(cmds
            .iter()
            .all(|c| c["damping"] == true && c["crc_ok"] == true && c["applied"] == true));
        assert!(
            r.commands_received as f64 >= 0.8 * sent[i] as f64 && r.commands_received <= sent[i],
            "robot {robot}: {} of {} commands received",
            r.commands_received,
            sent[i]
        );
        assert_eq!((r.commands_bad, r.commands_ignored), (0, 0));
        let damped: Vec<&LowState> = st
            .iter()
            .filter(|s| f64::from(s.tick) >= first_cmd * 1e3 + 20.0)
            .collect();
        let close = damped
            .iter()
            .flat_map(|s| s.motor_state[..12].iter())
            .filter(|m| (f64::from(m.tau_est) + 2.0 * f64::from(m.dq)).abs() < 0.3)
            .count();
        assert!(
            close as f64 >= 0.9 * (12 * damped.len()) as f64,
            "robot {robot}: {close} of {} motor states follow the damper",
            12 * damped.len()
        );

        // The trunk sinks once damped (the stand-in hold would have kept it up).
        let z_at_cmd = events(&lines, "state")
            .find(|l| l["t"].as_f64().unwrap() >= first_cmd)
            .map(|l| l["trunk_z"][i].as_f64().unwrap())
            .unwrap();
        assert!(
            r.min_trunk_z_last_s_m < z_at_cmd - 0.05,
            "robot {robot}: trunk {z_at_cmd:.3} m at the first command, {:.3} m in the last second",
            r.min_trunk_z_last_s_m
        );
    }
}

#[test]
fn faults_are_injected_once_and_sport_mode_ignores_commands() {
    let dir = tempfile::tempdir().unwrap();
    let out: PathBuf = dir.path().join("bridge");
    let parts = [63, 64].map(|d| participant(d, Ipv4Addr::LOCALHOST).unwrap());
    let mut links = parts.each_ref().map(|p| ControllerLink::on(p).unwrap());
    // Long enough never to end by itself: SIGTERM ends it.
    let mut bridge = Bridge::spawn(&[
        "--duration",
        "60",
        "--domains",
        "63,64",
        "--start",
        "standing",
        "--fault",
        "corrupt_crc@1.0",
        "--fault",
        "nan@1.5",
        "--fault-robot",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);

    // Robot 1 gets valid dampers (sport mode ignores them), robot 2 commands with a wrong CRC.
    let good = damping();
    let mut bad = damping();
    bad.crc ^= 1;
    let mut states: [Vec<LowState>; 2] = Default::default();
    let mut terminated = false;
    let start = Instant::now();
    loop {
        let running = bridge.running();
        for i in 0..2 {
            while let Some(s) = links[i].try_take().unwrap() {
                links[i].write(if i == 0 { good } else { bad }).unwrap();
                states[i].push(s);
            }
        }
        if !running {
            break;
        }
        if !terminated && states.iter().all(|v| v.last().is_some_and(|s| s.tick >= 2000)) {
            let status = Command::new("kill")
                .args(["-TERM", &bridge.id().to_string()])
                .status()
                .unwrap();
            assert!(status.success());
            terminated = true;
        }
        assert!(start.elapsed() < HANG_GUARD, "the bridge hangs");
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(terminated);
    let (lines, summary) = bridge.finish(&out);
    assert_eq!(summary.ended_by, EndedBy::Signal);
    assert!(summary.duration_s >= 2.0 && summary.duration_s < 60.0);

    for i in 0..2 {
        assert!(
            states[i][0].tick < 1000,
            "robot {}: first state only at tick {}: the faults happened before this reader matched",
            i + 1,
            states[i][0].tick
        );
        assert_rate(&states[i], i + 1);
    }
    assert!(states[0]
        .iter()
        .all(|s| s.crc_ok() && s.motor_state[0].q.is_finite()));
    let bad_crc: Vec<u32> = states[1].iter().filter(|s| !s.crc_ok()).map(|s| s.tick).collect();
    assert_eq!(bad_crc, [1000], "robot 2: ticks of the states with a bad CRC");
    let nan: Vec<&LowState> = states[1].iter().filter(|s| s.motor_state[0].q.is_nan()).collect();
    assert_eq!(nan.len(), 1, "robot 2: states with a NaN");
    assert!(nan[0].crc_ok() && nan[0].tick == 1500);
    let faults: Vec<(&str, u64)> = events(&lines, "fault")
        .map(|f| (f["kind"].as_str().unwrap(), f["tick"].as_u64().unwrap()))
        .collect();
    assert_eq!(faults, [("corrupt_crc", 1000), ("nan", 1500)]);
    assert!(events(&lines, "fault").all(|f| f["robot"] == 2 && f["mono_ns"].as_u64().is_some()));

    // Sport mode: valid commands counted as ignored, the robot held standing; bad ones counted as bad.
    let [r1, r2] = [&summary.robots[0], &summary.robots[1]];
    assert!(r1.commands_received > 0 && r1.commands_ignored == r1.commands_received);
    assert_eq!((r1.commands_applied, r1.commands_bad), (0, 0));
    assert!(r2.commands_received > 0 && r2.commands_bad == r2.commands_received);
    assert!(events(&lines, "command")
        .filter(|c| c["robot"] == 2)
        .all(|c| c["crc_ok"] == false && c["applied"] == false));
    for r in [r1, r2] {
        assert!(r.released_t.is_none());
        assert!(
            r.min_trunk_z_m > 0.2,
            "trunk down to {} m in sport mode",
            r.min_trunk_z_m
        );
    }
}

/// The odometry as the runtime reads it, on each robot's domain: poses taken every 1/20 s of simulated
/// time, stamped with `CLOCK_MONOTONIC` at the take and published 80 ms later in that clock
/// (`--pose-rate 20 --pose-latency-ms 80`), so that a reader on the same host sees at least the latency
/// between stamp and arrival; the
/// message is what the log says it is, its covariance the model's; robot 2's odometry stops at 2.5 s
/// (`--pose-fault drop_at:2.5`) while robot 1's goes on.
#[test]
fn odometry_arrives_at_its_rate_after_its_latency_and_stops_at_the_drop() {
    let dir = tempfile::tempdir().unwrap();
    let out: PathBuf = dir.path().join("bridge");
    let parts = [65, 66].map(|d| participant(d, Ipv4Addr::LOCALHOST).unwrap());
    let mut readers = parts
        .each_ref()
        .map(|p| PoseReader::on(p, ROBOT_ODOM_TOPIC, PoseKind::Odometry).unwrap());
    let mut bridge = Bridge::spawn(&[
        "--duration",
        "4",
        "--domains",
        "65,66",
        "--pose-rate",
        "20",
        "--pose-latency-ms",
        "80",
        "--pose-fault",
        "drop_at:2.5",
        "--fault-robot",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    // Each sample with the monotonic time it was taken from the reader.
    let mut received: [Vec<(PoseSample, u64)>; 2] = Default::default();
    let start = Instant::now();
    loop {
        let running = bridge.running();
        for i in 0..2 {
            while let Some(s) = readers[i].try_take().unwrap() {
                received[i].push((s, monotonic_ns()));
            }
        }
        if !running {
            break;
        }
        assert!(start.elapsed() < HANG_GUARD, "the bridge hangs");
        std::thread::sleep(Duration::from_millis(1));
    }
    let (lines, summary) = bridge.finish(&out);
    let (period, latency, drop_at) = (0.05, 0.08, 2.5);
    let f = |v: &Value| v.as_f64().unwrap();
    let v3 = |v: &Value| [0, 1, 2].map(|k| f(&v[k]));

    for i in 0..2 {
        let robot = i + 1;
        let poses: Vec<&Value> = events(&lines, "pose").filter(|l| l["robot"] == robot).collect();
        // Simulated time: one pose per period from 0 (at the first 1 ms step on or after it), each due the
        // latency after it was taken.
        let taken: Vec<f64> = poses.iter().map(|l| f(&l["taken_t"])).collect();
        for (k, t) in taken.iter().enumerate() {
            let scheduled = k as f64 * period;
            assert!(
                *t >= scheduled - 1e-9 && *t < scheduled + 1e-3 + 1e-9,
                "robot {robot}: pose {k} taken at {t} s"
            );
        }
        assert!(taken.len() >= 78, "robot {robot}: {} poses over 4 s", taken.len());
        for l in &poses {
            assert_eq!(
                l["tick"].as_u64().unwrap(),
                (f(&l["taken_t"]) * 1e3).round() as u64
            );
            let wall = (l["mono_ns"].as_i64().unwrap() - l["stamp_ns"].as_i64().unwrap()) as f64 * 1e-9;
            assert!(
                wall >= latency,
                "robot {robot}: published {wall} s after its stamp"
            );
            let published = robot == 1 || f(&l["t"]) < drop_at;
            assert_eq!(l["published"], published, "robot {robot} at {}", l["t"]);
            let error = [0, 1, 2].map(|k| v3(&l["measured"]["position"])[k] - v3(&l["truth"]["position"])[k]);
            assert!(
                error.iter().all(|e| e.abs() < 0.1),
                "robot {robot}: measured {error:?} m off the truth"
            );
        }
        let published: Vec<&&Value> = poses.iter().filter(|l| l["published"] == true).collect();
        let r = &summary.robots[i];
        assert_eq!(r.poses_published, published.len() as u64);
        assert_eq!(r.poses_dropped, (poses.len() - published.len()) as u64);
        if robot == 2 {
            assert!(r.poses_dropped >= 28 && r.poses_published >= 48, "robot 2: {r:?}");
        }

        // What arrived is what the log says was published, in order, with the model's covariance.
        let got = &received[i];
        assert!(!got.is_empty(), "robot {robot}: no odometry received");
        let mut at = 0;
        for (s, arrived) in got {
            let k = published[at..]
                .iter()
                .position(|l| l["stamp_ns"].as_i64() == Some(s.stamp_ns))
                .unwrap_or_else(|| {
                    panic!(
                        "robot {robot}: a pose stamped {} not published in order",
                        s.stamp_ns
                    )
                });
            let l = published[at + k];
            at += k + 1;
            assert_eq!(s.frame_id.as_str(), "odom");
            // The log's numbers went through serde_json's parser, which may miss by an ulp.
            let logged = v3(&l["measured"]["position"]);
            assert!(
                (0..3).all(|k| (s.position[k] - logged[k]).abs() < 1e-12),
                "robot {robot}: received {:?}, logged {logged:?}",
                s.position
            );
            let c = s.position_covariance.expect("Odometry carries a covariance");
            assert_eq!(
                (c[(0, 0)], c[(1, 1)], c[(2, 2)], c[(0, 1)]),
                (2.25e-4, 2.25e-4, 2.25e-4, 0.0)
            );
            let wall = (*arrived as i64 - s.stamp_ns) as f64 * 1e-9;
            assert!(wall >= latency, "robot {robot}: arrived {wall} s after its stamp");
        }
        // Best effort on loopback, from the first arrival on: few lost.
        let first = published
            .iter()
            .position(|l| l["stamp_ns"].as_i64() == Some(got[0].0.stamp_ns))
            .unwrap();
        assert!(
            got.len() as f64 >= 0.9 * (published.len() - first) as f64,
            "robot {robot}: {} of {} poses arrived",
            got.len(),
            published.len() - first
        );
        let mut waits: Vec<f64> = got
            .iter()
            .map(|(s, a)| (*a as i64 - s.stamp_ns) as f64 * 1e-9)
            .collect();
        waits.sort_by(f64::total_cmp);
        println!(
            "robot {robot}: {} poses arrived of {} published, stamp to arrival median {:.1} ms, max {:.1} ms",
            got.len(),
            published.len(),
            waits[waits.len() / 2] * 1e3,
            waits[waits.len() - 1] * 1e3
        );
    }
    let drop: Vec<&Value> = events(&lines, "fault").collect();
    assert_eq!(drop.len(), 1);
    assert_eq!(
        (&drop[0]["kind"], &drop[0]["robot"]),
        (&Value::from("pose_drop"), &Value::from(2))
    );
    assert!(f(&drop[0]["t"]) >= drop_at && f(&drop[0]["t"]) < drop_at + period);
}

/// A scenario's push reaches MuJoCo at its time plus `--push-offset`: logged as it begins, and the pushed
/// robot (standing, held at its home pose before any command) moves the payload along the force, where
/// before the push it stood still.
#[test]
fn a_scenario_push_comes_at_its_time_plus_the_offset() {
    let dir = tempfile::tempdir().unwrap();
    let exp1 =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/exp1.toml")).unwrap();
    let scenario = dir.path().join("pushed.toml");
    std::fs::write(
        &scenario,
        format!("{exp1}\n[[pushes]]\nt0 = 0.2\nt1 = 0.4\nbody = \"robot2\"\nforce = [0.0, 150.0, 0.0]\n"),
    )
    .unwrap();
    let out = dir.path().join("out");
    let args = [
        "--domains",
        "93,94",
        "--duration",
        "1.2",
        "--push-offset",
        "0.3",
        "--start",
        "standing",
    ];
    let bridge = Bridge::spawn_scenario(
        &scenario,
        &[&args[..], &["--out", out.to_str().unwrap()]].concat(),
    );
    let (lines, _) = bridge.finish(&out);
    let pushes: Vec<&Value> = events(&lines, "push").collect();
    assert_eq!(pushes.len(), 1, "{pushes:?}");
    let at = pushes[0]["t"].as_f64().unwrap();
    assert!((at - 0.5).abs() < 0.0015, "the push began at {at} s");
    assert_eq!(pushes[0]["body"], "robot2");
    let y_at = |t: f64| {
        events(&lines, "state")
            .find(|e| e["t"].as_f64().unwrap() >= t - 1e-9)
            .map(|e| e["payload_xy"][1].as_f64().unwrap())
            .unwrap()
    };
    let (before, start, end) = (y_at(0.1), y_at(0.5), y_at(1.1));
    assert!(
        (start - before).abs() < 1e-3,
        "the payload moved before the push: {before} → {start}"
    );
    assert!(
        end - start > 0.005,
        "the push moved the payload {} m",
        end - start
    );
}

#[test]
fn bad_flags_are_refused_by_name() {
    for (flag, value) in [
        ("--pose-fault", "drop:1"),
        ("--pose-fault", "drop_at:-1"),
        ("--pose-rate", "0"),
        ("--pose-latency-ms", "-5"),
        ("--push-offset", "-1"),
        ("--fault", "bogus@1"),
        ("--fault", "tilt@-1"),
        ("--fault", "tilt"),
        ("--start", "sitting"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        // `--flag=value`: a value starting with `-` would read as another flag.
        let arg = format!("{flag}={value}");
        let out = Bridge::spawn(&[&arg, "--duration", "1", "--out", dir.path().to_str().unwrap()]).output();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{flag} {value} accepted");
        assert!(stderr.contains(flag), "{flag} {value}: {stderr}");
    }
}

/// The default start: both robots on the floor with folded legs — the joints at [`LYING_Q`], all four feet
/// carrying weight in MuJoCo's contacts, the trunk where the kinematics puts a base whose feet touch the
/// floor (`stand_height`), held there through sport mode. And the lasting faults, into robot 1's states
/// from their times: each state from then on carries its fault (and a right CRC), none before; robot 2's
/// states stay healthy.
#[test]
fn robots_start_lying_and_lasting_faults_strike_every_state_from_their_time() {
    let dir = tempfile::tempdir().unwrap();
    let out: PathBuf = dir.path().join("bridge");
    let parts = [67, 68].map(|d| participant(d, Ipv4Addr::LOCALHOST).unwrap());
    let mut links = parts.each_ref().map(|p| ControllerLink::on(p).unwrap());
    let faults = [
        ("tilt", 0.4),
        ("hot_motor", 0.5),
        ("motor_error", 0.6),
        ("battery_low", 0.7),
        ("remote_stop", 0.8),
        ("frozen_tick", 1.0),
        ("motor_lost", 1.1),
    ];
    let mut args: Vec<String> = ["--duration", "1.6", "--domains", "67,68", "--fault-robot", "1"]
        .map(String::from)
        .to_vec();
    for (kind, at) in faults {
        args.extend(["--fault".into(), format!("{kind}@{at}")]);
    }
    args.extend(["--out".into(), out.to_str().unwrap().into()]);
    let mut bridge = Bridge::spawn(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let mut states: [Vec<LowState>; 2] = Default::default();
    let start = Instant::now();
    loop {
        let running = bridge.running();
        for i in 0..2 {
            while let Some(s) = links[i].try_take().unwrap() {
                states[i].push(s);
            }
        }
        if !running {
            break;
        }
        assert!(start.elapsed() < HANG_GUARD, "the bridge hangs");
        std::thread::sleep(Duration::from_millis(1));
    }
    let (lines, _) = bridge.finish(&out);
    // When each struck, in simulated ms (the state's tick stops at 1000 with the clock).
    let struck: Vec<(&str, u64)> = events(&lines, "fault")
        .map(|f| {
            (
                f["kind"].as_str().unwrap(),
                (f["t"].as_f64().unwrap() * 1e3).round() as u64,
            )
        })
        .collect();
    let expected: Vec<(&str, u64)> = faults.iter().map(|&(k, at)| (k, (at * 1e3) as u64)).collect();
    assert_eq!(struck, expected);

    // Lying: folded joints, every foot loaded, the trunk at the folded legs' height.
    let d = RobotDescription::go2();
    let lying_z = d.stand_height(&[LYING_Q; 4]);
    for i in 0..2 {
        assert!(
            states[i][0].tick < 300,
            "robot {}: first state at tick {}",
            i + 1,
            states[i][0].tick
        );
        for s in &states[i] {
            assert!(s.crc_ok(), "robot {} tick {}: bad CRC", i + 1, s.tick);
            for j in 0..12 {
                let e = f64::from(s.motor_state[j].q) - LYING_Q[j % 3];
                assert!(
                    e.abs() < 0.1,
                    "robot {} tick {}: motor {j} {e:+.3} rad off the lying pose",
                    i + 1,
                    s.tick
                );
            }
            if s.tick >= 100 {
                assert!(
                    s.foot_force.iter().all(|&f| f > 5),
                    "robot {} tick {}: feet {:?}",
                    i + 1,
                    s.tick,
                    s.foot_force
                );
            }
        }
    }
    // MuJoCo's contacts hold each trunk where our kinematics puts a level base whose feet touch the floor
    // at the joint angles it reports (the hold's PD lets the legs sag a little under the payload), and it
    // stays low: nothing stands it up.
    let mut compared = 0;
    for state in events(&lines, "state").filter(|l| (0.1..1.0).contains(&l["t"].as_f64().unwrap())) {
        let tick = (state["t"].as_f64().unwrap() * 1e3).round() as u32;
        for i in 0..2 {
            let Some(s) = states[i].iter().find(|s| s.tick == tick) else {
                continue;
            };
            let q: [[f64; 3]; 4] =
                core::array::from_fn(|l| core::array::from_fn(|j| f64::from(s.motor_state[3 * l + j].q)));
            let (z, kinematic) = (state["trunk_z"][i].as_f64().unwrap(), d.stand_height(&q));
            assert!(
                (z - kinematic).abs() < 0.005,
                "robot {} tick {tick}: trunk at {z:.4} m, its legs' height {kinematic:.4} m",
                i + 1
            );
            assert!(z < lying_z + 0.01, "robot {} rose to {z:.4} m lying", i + 1);
            compared += 1;
        }
    }
    assert!(compared > 100, "{compared} trunk heights compared");

    // Robot 2 is healthy throughout; robot 1 from each fault's time on.
    let healthy = |s: &LowState| {
        tilt(&s.imu_state.quaternion.map(f64::from)) < 0.05
            && s.motor_state[..12]
                .iter()
                .all(|m| m.temperature == MOTOR_TEMPERATURE_C && m.reserve[0] == 0)
            && s.bms_state.soc == 100
            && Remote::decode(&s.wireless_remote) == Remote::default()
    };
    assert!(states[1].iter().all(healthy));
    let before: Vec<&LowState> = states[0].iter().filter(|s| s.tick < 400).collect();
    assert!(before.len() > 100 && before.iter().all(|s| healthy(s)));
    let (mut frozen, mut lost) = (0, Vec::new());
    for s in states[0].iter().filter(|s| s.tick >= 400) {
        let t = s.tick;
        let angle = tilt(&s.imu_state.quaternion.map(f64::from));
        assert!((angle - FAULT_TILT_RAD).abs() < 0.05, "tick {t}: tilt {angle}");
        let rpy_roll = f64::from(s.imu_state.rpy[0]);
        assert!(
            (rpy_roll.abs() - FAULT_TILT_RAD).abs() < 0.05,
            "tick {t}: rpy roll {rpy_roll}"
        );
        let m = &s.motor_state[0];
        assert_eq!(m.temperature == FAULT_TEMPERATURE_C, t >= 500, "tick {t}");
        assert_eq!(m.reserve[0] == FAULT_MOTOR_ERROR, t >= 600, "tick {t}");
        assert_eq!(s.bms_state.soc == FAULT_BATTERY_PERCENT, t >= 700, "tick {t}");
        assert_eq!(Remote::decode(&s.wireless_remote).stop(), t >= 800, "tick {t}");
        assert!(t <= 1000, "tick {t} after the clock froze at 1000");
        frozen += usize::from(t == 1000);
        lost.push(m.lost);
    }
    // The lost count is 0 until 1.1 s, then rises by one a state (the states after that are the last
    // 0.5 s of the run, at 500 Hz; the reader may miss a few).
    let rising: Vec<u32> = lost.iter().copied().skip_while(|&n| n == 0).collect();
    assert!(rising.len() > 200, "{} states with lost packets", rising.len());
    assert!(
        rising.windows(2).all(|w| w[1] > w[0]),
        "lost counts not rising: {rising:?}"
    );
    let last = *rising.last().unwrap();
    assert!(
        last as usize >= rising.len() && last < 260,
        "{last} lost after {} states",
        rising.len()
    );
    // The stream goes on at its rate with the clock stopped: 0.6 s of states at 500 Hz.
    assert!(frozen > 200, "{frozen} states with the frozen tick");
}
