//! `tandem-go2 run` against `tandem-sim bridge --plant mujoco` over DDS on loopback: the runtime drives
//! the simulated Go2s exactly as it would real ones (ReleaseMode RPC, rt/lowstate in, rt/lowcmd out, each
//! robot on its own domain).
//!
//! - Every run starts like two Go2s after ReleaseMode: lying, legs folded (the bridge's default start), and
//!   the runtime stands them up.
//! - exp1 end to end with each robot's LiDAR odometry fused: both robots up, the team at the goal and
//!   holding it for 30 s, `min_h ≥ 0` (MuJoCo's truth) throughout, the estimate within 5 cm; and with the
//!   pose source dropped mid-run: a hold, never a breach, the estimate's drift on leg odometry bounded. Both
//!   write the estimate's error over time (CSV and SVG) into `target/e2e/`.
//! - Faults: a corrupted CRC, a NaN, a frozen robot clock, a tilted trunk, an overheated motor, a motor
//!   error, lost motor packets, a low battery and the remote's stop in the bridge's states; the bridge
//!   killed, the keyboard e-stop, SIGINT; and the runtime's own threads (panics, errors, stalls, stale
//!   plans, failed solves, a NaN torque). Each puts both robots into damping within 20 ms of its
//!   detection, each detection within its monitor's wait, and nothing panics but what was injected.
//!
//! Latencies are asserted in the runtime's own clock (its WBC ticks, from its MCAP log), which a freeze of
//! the shared machine does not stretch; the wall-clock latency seen on the wire (the bridge's log of the
//! commands it received, or this test's own DDS reader when the bridge is dead) is asserted too unless a
//! stall was reported in that window, in which case the stall is printed.
//!
//! Needs a `tandem-sim` built with `--features mujoco`, named by `TANDEM_SIM_BRIDGE` (tools/test-all.sh
//! sets it); without it the tests skip, unless `CI_REQUIRE_PIN=1`. The runs share the machine's two cores
//! with MuJoCo, so they run one at a time.

use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::Value;
use tandem_mission::scenario::Scenario;
use tandem_mission::setup::Setup;
use tandem_testkit::{file_from_env, root, Proc};

/// One run at a time: each is three real-time processes on two cores.
static SERIAL: Mutex<()> = Mutex::new(());

/// The deadline of the issue: fault to damping (s).
const DAMPING_WITHIN_S: f64 = 0.020;

fn bridge_bin() -> Option<PathBuf> {
    file_from_env("TANDEM_SIM_BRIDGE", "a tandem-sim built with --features mujoco")
}

/// The stale-state threshold of the runs that do not test it (ms). This machine freezes the simulator's
/// process for up to ~180 ms at a time (the bridge logs 2–4 stalls a second), independently of the
/// runtime, and a frozen simulator is a silent robot: at the issue's 10 ms most runs of several seconds
/// trip the stale-state fault (measured). The stale check is tested at 10 ms where it is the point: when
/// the bridge is killed.
const STALE_MS_UNTESTED: f64 = 400.0;

/// Each robot's pose source as the bridge publishes it: its LiDAR odometry on the Go2's topic, stamped
/// with this machine's monotonic clock.
const POSE_SOURCE: &str = r#"[robot.pose]
topic = "rt/utlidar/robot_odom"
kind = "odometry"
stamp_clock = "monotonic"
"#;

/// A runtime configuration for the bridge's domains, in `dir`: each robot fuses the bridge's LiDAR
/// odometry, as a deployed team would its localization. `extras` adds lines to its `[runtime]` section and
/// to its scenario's `[controller]` table.
fn config(dir: &Path, scenario: &str, domains: [u16; 2], stale_ms: f64, extras: &RuntimeExtras) -> PathBuf {
    let scenario = runtime_scenario(dir, scenario, extras.controller_toml);
    let (pose, runtime) = (POSE_SOURCE, extras.runtime_toml);
    let text = format!(
        r#"scenario = "{}"
[runtime]
connect_timeout_s = 10.0
{runtime}
[safety]
stale_ms = {}
[[robot]]
name = "robot1"
interface = "lo"
domain = {}
{pose}
[[robot]]
name = "robot2"
interface = "lo"
domain = {}
{pose}
"#,
        scenario.display(),
        stale_ms,
        domains[0],
        domains[1]
    );
    let path = dir.join("go2.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The scenario the runtime runs: the shipped `scenario`, or with `controller` lines a copy of it in `dir`
/// whose `[controller]` table gains them. The bridge's plant stays on the shipped one: what it simulates is
/// the truth, whatever the controller is told.
fn runtime_scenario(dir: &Path, scenario: &str, controller: &str) -> PathBuf {
    let shipped = tandem_testkit::shipped_scenario(scenario);
    if controller.is_empty() {
        return shipped;
    }
    let text = std::fs::read_to_string(&shipped).unwrap();
    let table = "\n[controller]\n";
    assert!(
        text.contains(table),
        "{} has no [controller] table",
        shipped.display()
    );
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text.replacen(table, &format!("{table}{controller}\n"), 1)).unwrap();
    path
}

struct Run {
    bridge: Proc,
    runtime: Proc,
    dir: tempfile::TempDir,
}

/// Starts the bridge on the shipped scenario `scenario` (with `bridge_args`) and then the runtime for
/// `runtime_s` seconds.
fn start(
    bin: &Path,
    scenario: &str,
    domains: [u16; 2],
    durations: (f64, f64),
    stale_ms: f64,
    bridge_args: &[&str],
) -> Run {
    start_with(
        bin,
        scenario,
        domains,
        durations,
        stale_ms,
        bridge_args,
        &RuntimeExtras::default(),
    )
}

/// What a run adds to the runtime: arguments (an injected fault), lines of its `[runtime]` section and
/// of its scenario's `[controller]` table ([`runtime_scenario`]).
#[derive(Default)]
struct RuntimeExtras<'a> {
    args: &'a [&'a str],
    runtime_toml: &'a str,
    controller_toml: &'a str,
}

/// [`start`] with `extras` for the runtime.
fn start_with(
    bin: &Path,
    scenario: &str,
    domains: [u16; 2],
    (bridge_s, runtime_s): (f64, f64),
    stale_ms: f64,
    bridge_args: &[&str],
    extras: &RuntimeExtras,
) -> Run {
    let dir = tempfile::tempdir().unwrap();
    let mut b = Command::new(bin);
    b.arg("bridge")
        .arg(tandem_testkit::shipped_scenario(scenario))
        .args(["--plant", "mujoco", "--quiet"])
        .args(["--domains", &format!("{},{}", domains[0], domains[1])])
        .args(["--duration", &bridge_s.to_string()])
        .arg("--out")
        .arg(dir.path().join("bridge"))
        .args(bridge_args);
    let bridge = Proc::spawn("tandem-sim bridge", b);
    let mut r = Command::new(env!("CARGO_BIN_EXE_tandem-go2"));
    r.arg("run")
        .arg(config(dir.path(), scenario, domains, stale_ms, extras))
        .args(["--duration", &runtime_s.to_string()])
        .args(extras.args)
        .arg("--out")
        .arg(dir.path().join("runtime"));
    let runtime = Proc::spawn("tandem-go2 run", r);
    Run { bridge, runtime, dir }
}

fn no_panic(name: &str, out: &str, err: &str) {
    assert!(
        !out.contains("panicked") && !err.contains("panicked"),
        "{name} panicked\nstdout:\n{out}\nstderr:\n{err}"
    );
}

/// Waits for the runtime, checks it exited cleanly, and returns its summary and MCAP log.
fn finish_runtime(run: &mut Run, limit: Duration) -> (Value, Telemetry) {
    let (status, out, err) = run.runtime.finish(limit);
    no_panic("tandem-go2", &out, &err);
    assert!(
        status.success(),
        "tandem-go2 failed ({status})\nstdout:\n{out}\nstderr:\n{err}"
    );
    let dir = run.dir.path().join("runtime");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    (summary, Telemetry::read(&dir.join("run.mcap")))
}

/// Waits for the bridge and returns its summary and log lines.
fn finish_bridge(run: &mut Run, limit: Duration) -> (Value, Vec<Value>) {
    let (status, out, err) = run.bridge.finish(limit);
    no_panic("tandem-sim bridge", &out, &err);
    assert!(
        status.success(),
        "bridge failed ({status})\nstdout:\n{out}\nstderr:\n{err}"
    );
    let dir = run.dir.path().join("bridge");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    (summary, bridge_log(&dir))
}

/// The bridge's log so far (empty before the bridge has made it).
fn bridge_log(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("bridge.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The runtime's MCAP log, read with the `mcap` crate (an independent reader of tandem's writer).
struct Telemetry {
    wbc: [Vec<Value>; 2],
    nmpc: Vec<Value>,
    events: Vec<Value>,
}

impl Telemetry {
    fn read(path: &Path) -> Telemetry {
        let bytes = std::fs::read(path).unwrap();
        let mut t = Telemetry {
            wbc: [Vec::new(), Vec::new()],
            nmpc: Vec::new(),
            events: Vec::new(),
        };
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let v: Value = serde_json::from_slice(&m.data).unwrap();
            match m.channel.topic.as_str() {
                "/tandem/wbc/robot1" => t.wbc[0].push(v),
                "/tandem/wbc/robot2" => t.wbc[1].push(v),
                "/tandem/nmpc" => t.nmpc.push(v),
                "/tandem/event" => t.events.push(v),
                _ => {}
            }
        }
        t
    }

    /// The first fault event (of any robot) and its robot, 0-based.
    fn first_fault(&self) -> (usize, Value) {
        let e = self
            .events
            .iter()
            .find(|e| e["kind"] == "fault")
            .unwrap_or_else(|| panic!("no fault in {:#?}", self.events));
        (e["robot"].as_u64().unwrap() as usize - 1, e.clone())
    }

    /// Robot `i`'s first damping tick, and a check that it damps from there on.
    fn damping_from(&self, i: usize) -> &Value {
        let at = self.wbc[i]
            .iter()
            .position(|r| r["damping"] == true)
            .unwrap_or_else(|| panic!("robot {} never damps", i + 1));
        let later = &self.wbc[i][at..];
        assert!(
            later
                .iter()
                .all(|r| r["damping"] == true && r["kp"].as_array().unwrap().iter().all(|k| f(k) == 0.0)),
            "robot {} left damping",
            i + 1
        );
        &self.wbc[i][at]
    }

    fn stalls_between(&self, from_ns: f64, to_ns: f64) -> Vec<&Value> {
        self.events
            .iter()
            .filter(|e| e["kind"] == "stall" && (from_ns..=to_ns + 0.2e9).contains(&f(&e["mono_ns"])))
            .collect()
    }
}

/// Both robots' damping began within 20 ms of the moment `anchor_ns`, each measured in its own loop's
/// clock (from its first tick at or after `anchor_ns`); returns their first damping records.
fn damped_within(tel: &Telemetry, anchor_ns: f64, what: &str) -> [Value; 2] {
    [0, 1].map(|i| {
        let anchor = tel.wbc[i]
            .iter()
            .find(|r| f(&r["mono_ns"]) >= anchor_ns)
            .unwrap_or_else(|| panic!("{what}: robot {} has no tick after the fault", i + 1));
        let d = tel.damping_from(i);
        let latency = f(&d["t"]) - f(&anchor["t"]);
        eprintln!(
            "{what}: robot {} damping {:.1} ms after the fault (its loop's clock)",
            i + 1,
            latency * 1e3
        );
        assert!(
            (-1e-9..=DAMPING_WITHIN_S).contains(&latency),
            "{what}: robot {} damping {latency} s after the fault",
            i + 1
        );
        d.clone()
    })
}

/// The wire's latency from `fault_ns` to the first damping command per robot (`first_damping_ns`), asserted
/// within `wait_s` (the monitor's own wait, 0 for most) plus 20 ms unless a stall was reported in between.
fn wire_within(what: &str, fault_ns: f64, wait_s: f64, first_damping_ns: [f64; 2], stalls: &[&Value]) {
    for (i, d) in first_damping_ns.iter().enumerate() {
        let latency = (d - fault_ns) * 1e-9;
        eprintln!(
            "{what}: robot {} damping on the wire {:.1} ms after the fault",
            i + 1,
            latency * 1e3
        );
        if stalls.is_empty() {
            assert!(
                latency <= wait_s + DAMPING_WITHIN_S,
                "{what}: robot {} damping on the wire after {latency} s",
                i + 1
            );
        } else {
            eprintln!("{what}: not asserted on the wire: stalls reported in the window: {stalls:?}");
        }
    }
}

/// The bridge's first damping command of each robot at or after `from_ns`, and a check that every later
/// command is damping too.
fn bridge_damping(log: &[Value], from_ns: f64) -> [f64; 2] {
    [1, 2].map(|robot| {
        let cmds: Vec<&Value> = log
            .iter()
            .filter(|e| e["event"] == "command" && e["robot"] == robot && f(&e["mono_ns"]) >= from_ns)
            .collect();
        let at = cmds
            .iter()
            .position(|c| c["damping"] == true)
            .unwrap_or_else(|| panic!("the bridge received no damping command of robot {robot}"));
        assert!(
            cmds[at..].iter().all(|c| c["damping"] == true),
            "robot {robot} left damping"
        );
        f(&cmds[at]["mono_ns"])
    })
}

/// MuJoCo's payload distance to the goal when a held run stops, at most: measured 2.3–3.5 cm on exp1 and
/// exp2 (4.3 cm on exp4a), most of it the pose source's drift (1 cm/√m over 5 m: 2.2 cm, one σ).
const GOAL_REACHED_M: f64 = 0.06;

/// The bridge's run and the runtime's on it, long enough for exp1's 5 m and then 30 s at the goal:
/// bridge and runtime durations, s.
const HELD_RUN_S: (f64, f64) = (64.0, 60.0);

/// What a mission's run gave: the runtime's summary and log, the bridge's summary, the payload estimate's error
/// over the NMPC's lead ([`estimate_error`]) and MuJoCo's payload distance to the goal when the runtime
/// stopped (the bridge's summary says where it ended after the robots were damped and sat down).
struct Mission {
    summary: Value,
    tel: Telemetry,
    bridge: Value,
    error: Vec<[f64; 2]>,
    distance_at_stop: f64,
}

/// What every mission's run must show (the runtime's summary and log, the bridge's summary and log): it went
/// through its start sequence and ended by its duration without a fault, the NMPC led for at least
/// `following_s`, both robots stayed up, every body stayed clear in MuJoCo's truth, every command was good.
/// Returns the estimate's error over the NMPC's lead (below) and MuJoCo's payload distance to the goal at
/// the runtime's stop.
fn healthy_run(
    summary: &Value,
    tel: &Telemetry,
    bridge: &Value,
    log: &[Value],
    following_s: f64,
) -> (Vec<[f64; 2]>, f64) {
    assert_eq!(summary["stop"], "end of run");
    assert_eq!(summary["release_mode"], serde_json::json!([0, 0]));
    for r in summary["robots"].as_array().unwrap() {
        assert_eq!(r["fault"], "stop", "{r}");
    }
    let follow_ns = tel
        .events
        .iter()
        .find(|e| e["kind"] == "phase" && e["phase"] == "follow" && e["robot"].is_null())
        .map(|e| f(&e["mono_ns"]))
        .expect("the NMPC never started");
    let stop_ns = tel
        .events
        .iter()
        .find(|e| e["kind"] == "stop")
        .map(|e| f(&e["mono_ns"]))
        .unwrap();
    let led_s = (stop_ns - follow_ns) * 1e-9;
    assert!(led_s >= following_s, "the NMPC led for only {led_s} s");
    // 60 Hz, and state lines every 10 ms: at least 50 a second of each however loaded the machine.
    assert!(
        summary["nmpc_ticks"].as_u64().unwrap() as f64 >= 50.0 * following_s,
        "{summary}"
    );
    assert_eq!(summary["records_dropped"], 0, "{summary}");

    let states: Vec<&Value> = log
        .iter()
        .filter(|e| e["event"] == "state" && (follow_ns..stop_ns).contains(&f(&e["mono_ns"])))
        .collect();
    assert!(
        states.len() as f64 > 50.0 * following_s,
        "{} state lines while following",
        states.len()
    );
    let lowest = states
        .iter()
        .flat_map(|s| s["trunk_z"].as_array().unwrap().iter().map(f))
        .fold(f64::INFINITY, f64::min);
    eprintln!("lowest trunk while following: {lowest:.3} m");
    // A centimetre under the lowest measured (exp1 0.26–0.28 m, exp2's heavy payload 0.249 m): the trot's
    // bob passes, a robot sinking under its load does not.
    let header = log.iter().find(|e| e["event"] == "header").expect("no header");
    let floor = if header["scenario"] == "exp2" { 0.235 } else { 0.25 };
    assert!(lowest >= floor, "a trunk sank to {lowest} m (floor {floor} m)");
    let min_h = f(&bridge["min_h_after_first_command_m"]);
    eprintln!("MuJoCo's true min h after the first command: {min_h:.3} m");
    assert!(min_h >= 0.0, "min_h {min_h} m");
    assert_eq!(bridge["robots"][0]["commands_bad"], 0);
    assert_eq!(bridge["robots"][1]["commands_bad"], 0);
    // The robots started on the floor with folded legs, as Go2s after ReleaseMode, and the runtime stood
    // them up (the lowest trunk while following, above).
    assert_eq!(header["start"], "lying", "{header}");
    let lying = &log.iter().find(|e| e["event"] == "state").expect("no state line")["trunk_z"];
    assert!(
        lying.as_array().unwrap().iter().all(|z| f(z) < 0.15),
        "the robots did not start lying: trunks at {lying}"
    );
    let goal = &header["goal"];
    let end = &states.last().expect("no state line")["payload_xy"];
    let distance_at_stop = (f(&end[0]) - f(&goal[0])).hypot(f(&end[1]) - f(&goal[1]));
    (estimate_error(tel, &states), distance_at_stop)
}

/// A run of the bridge and the runtime on a shipped scenario (`start_with`'s arguments), waited for (the
/// runtime's and the bridge's summaries printed) and checked by `healthy_run` for `following_s`. `None` (the
/// test skips) without a bridge.
fn mission_run(
    scenario: &str,
    domains: [u16; 2],
    durations: (f64, f64),
    stale_ms: f64,
    bridge_args: &[&str],
    following_s: f64,
    extras: &RuntimeExtras,
) -> Option<Mission> {
    let bin = bridge_bin()?;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut run = start_with(&bin, scenario, domains, durations, stale_ms, bridge_args, extras);
    let limit = Duration::from_secs_f64(durations.0 + 60.0);
    let (summary, tel) = finish_runtime(&mut run, limit);
    let (bridge, log) = finish_bridge(&mut run, limit);
    eprintln!("runtime summary: {summary:#}\nbridge summary: {bridge:#}");
    let (error, distance_at_stop) = healthy_run(&summary, &tel, &bridge, &log, following_s);
    Some(Mission {
        summary,
        tel,
        bridge,
        error,
        distance_at_stop,
    })
}

/// The payload's estimated position (the NMPC's team state, the robots' estimates reconstructed) against
/// MuJoCo's (the bridge's state line at or just before each NMPC tick, on the shared monotonic clock): per
/// NMPC tick, (seconds since the first, planar error in m).
fn estimate_error(tel: &Telemetry, states: &[&Value]) -> Vec<[f64; 2]> {
    let payload = 2 * 12;
    let first = tel.nmpc.first().map_or(0.0, |r| f(&r["mono_ns"]));
    tel.nmpc
        .iter()
        .filter_map(|r| {
            let at = f(&r["mono_ns"]);
            let i = states
                .partition_point(|s| f(&s["mono_ns"]) <= at)
                .checked_sub(1)?;
            let truth = states[i]["payload_xy"].as_array().unwrap();
            let x = r["x"].as_array().unwrap();
            let err = (f(&x[payload]) - f(&truth[0])).hypot(f(&x[payload + 1]) - f(&truth[1]));
            Some([(at - first) * 1e-9, err])
        })
        .collect()
}

/// Writes the error series as CSV and as an SVG line plot into `target/e2e/NAME/` (kept after the test, for
/// people to look at), marking `events` (time, label) with vertical lines; returns the folder.
fn plot_error(name: &str, series: &[[f64; 2]], events: &[(f64, &str)]) -> PathBuf {
    let dir = root().join("target/e2e").join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let csv: String = std::iter::once("t_s,payload_estimate_error_m\n".to_string())
        .chain(series.iter().map(|[t, e]| format!("{t:.3},{e:.5}\n")))
        .collect();
    std::fs::write(dir.join("estimate_error.csv"), csv).unwrap();
    let (w, h, m) = (900.0, 360.0, 50.0);
    let t_max = series.last().map_or(1.0, |p| p[0]).max(1.0);
    let e_max = series.iter().map(|p| p[1]).fold(0.05, f64::max) * 1.1;
    let (sx, sy) = (
        |t: f64| m + (w - 2.0 * m) * t / t_max,
        |e: f64| h - m - (h - 2.0 * m) * e / e_max,
    );
    let points: String = series
        .iter()
        .map(|[t, e]| format!("{:.1},{:.1} ", sx(*t), sy(*e)))
        .collect();
    let mut svg = format!(
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">
<rect width="100%" height="100%" fill="white"/>
<text x="{m}" y="20" font-size="14">{name}: payload estimate against MuJoCo's truth</text>
<line x1="{m}" y1="{y0}" x2="{x1}" y2="{y0}" stroke="black"/><line x1="{m}" y1="{m}" x2="{m}" y2="{y0}" stroke="black"/>
<text x="{x1}" y="{yl}" text-anchor="end">time since the NMPC's first tick, s ({t_max:.0})</text>
<text x="5" y="{m}">{e_max:.3} m</text><text x="5" y="{y0}">0</text>
<line x1="{m}" y1="{y5}" x2="{x1}" y2="{y5}" stroke="red" stroke-dasharray="4 4"/><text x="{x1}" y="{y5}" fill="red" text-anchor="end">5 cm</text>
<polyline fill="none" stroke="steelblue" stroke-width="1.5" points="{points}"/>
"##,
        y0 = h - m,
        x1 = w - m,
        yl = h - 15.0,
        y5 = sy(0.05),
    );
    for (t, label) in events {
        svg += &format!(
            r##"<line x1="{x:.1}" y1="{m}" x2="{x:.1}" y2="{y0}" stroke="gray"/><text x="{x:.1}" y="{yt}" fill="gray">{label}</text>
"##,
            x = sx(*t),
            y0 = h - m,
            yt = m - 5.0,
        );
    }
    svg += "</svg>\n";
    std::fs::write(dir.join("estimate_error.svg"), svg).unwrap();
    dir
}

/// Both robots' pose sources stayed: never lost, at least `received` samples each (15 Hz is published),
/// and almost all of them in time for the estimator's 0.5 s history.
fn pose_source_kept(summary: &Value, received: u64) {
    for (i, r) in summary["robots"].as_array().unwrap().iter().enumerate() {
        let pose = &r["pose"];
        eprintln!(
            "robot {}: pose source {pose}, σ max {} m",
            i + 1,
            r["max_position_std_m"]
        );
        assert_eq!(r["pose_lost"], 0, "robot {}: {r}", i + 1);
        let got = pose["received"].as_u64().unwrap();
        assert!(got >= received, "{pose}");
        assert!(pose["out_of_time"].as_u64().unwrap() * 20 <= got, "{pose}");
    }
}

/// The payload's estimate stayed within `bound` (m) of MuJoCo's over the whole `error` series; the series
/// is plotted first (`plot_error`), so that a failure leaves its picture.
fn estimate_within(name: &str, error: &[[f64; 2]], events: &[(f64, &str)], bound: f64) {
    let worst = error.iter().map(|p| p[1]).fold(0.0, f64::max);
    let dir = plot_error(name, error, events);
    eprintln!("estimate error: max {worst:.3} m (plot in {})", dir.display());
    assert!(worst < bound, "the payload's estimate was {worst} m off");
}

/// Seconds since the NMPC's first tick of the first event of `kind` (of any robot or the team).
fn event_time(tel: &Telemetry, kind: &str) -> Option<f64> {
    let first = f(&tel.nmpc.first()?["mono_ns"]);
    tel.events
        .iter()
        .find(|e| e["kind"] == kind)
        .map(|e| (f(&e["mono_ns"]) - first) * 1e-9)
}

/// exp1 end to end for 14 s with each robot fusing the bridge's LiDAR odometry (the part of the run this
/// machine completes reliably enough for CI): both robots up, the team advancing, every body clear in
/// MuJoCo's truth, the payload's estimate within 5 cm of the truth.
#[test]
fn exp1_end_to_end_against_the_mujoco_bridge() {
    let Some(Mission {
        summary,
        bridge,
        error,
        ..
    }) = mission_run(
        "exp1",
        [81, 82],
        (17.0, 14.0),
        STALE_MS_UNTESTED,
        &[],
        10.0,
        &RuntimeExtras::default(),
    )
    else {
        return;
    };
    // Measured 3.3 m (about 11 s of the NMPC's lead at exp1's pace); 2.5 m leaves room for a loaded
    // machine's late plans, not for a team that stalls.
    let progress = f(&bridge["progress_m"]);
    assert!(
        progress >= 2.5,
        "the payload advanced only {progress} m toward the goal"
    );
    pose_source_kept(&summary, 150);
    estimate_within("exp1_end_to_end", &error, &[], 0.05);
}

/// exp1 end to end with each robot fusing the bridge's LiDAR odometry: the team reaches the goal, holds
/// it for 30 s and more standing, every body clear in MuJoCo's truth throughout, the payload's estimate
/// within 5 cm of the truth.
#[test]
fn exp1_reached_and_held_for_30_s_with_the_pose_source() {
    let Some(Mission {
        summary,
        tel,
        error,
        distance_at_stop,
        ..
    }) = mission_run(
        "exp1",
        [81, 82],
        HELD_RUN_S,
        STALE_MS_UNTESTED,
        &[],
        50.0,
        &RuntimeExtras::default(),
    )
    else {
        return;
    };

    let hold = event_time(&tel, "hold").unwrap();
    let end = error.last().unwrap()[0];
    eprintln!("held from {hold:.1} s to {end:.1} s of the NMPC's clock");
    assert!(end - hold >= 30.0, "held for only {} s", end - hold);
    held_at_the_goal(&summary, distance_at_stop);

    pose_source_kept(&summary, (0.8 * 15.0 * HELD_RUN_S.1) as u64);
    estimate_within("exp1_held_with_pose", &error, &[(hold, "hold")], 0.05);
}

/// The run held because it reached the goal, and MuJoCo's payload stopped within [`GOAL_REACHED_M`] of it.
fn held_at_the_goal(summary: &Value, distance_at_stop: f64) {
    assert_eq!(summary["hold_reason"], "goal", "{summary}");
    eprintln!("MuJoCo's payload is {distance_at_stop:.3} m from the goal at the stop");
    assert!(
        distance_at_stop < GOAL_REACHED_M,
        "the payload is {distance_at_stop} m from the goal at the stop"
    );
}

/// exp2 end to end, the paper's heaviest payload: 11.2 kg in MuJoCo where the controller models 5 kg, each
/// robot fusing the bridge's LiDAR odometry — reached and held at the goal as in-process, without a fault,
/// every body clear in MuJoCo's truth, both trunks up. Measured (AMD EPYC): the hold from 21.2 s of the
/// runtime's clock, MuJoCo's payload 3.5 cm from the goal at the stop, min h 4.4 cm, lowest trunk 0.249 m.
/// Before the planner took the measured footholds robot 1 faulted on a joint limit at 10.3 s, before the
/// 120 ms touchdown settle at 21.3–21.7 s, past the goal (README, the parity table).
#[test]
fn exp2s_heavy_payload_reached_and_held() {
    let Some(Mission {
        summary,
        distance_at_stop,
        ..
    }) = mission_run(
        "exp2",
        [93, 94],
        (34.0, 30.0),
        STALE_MS_UNTESTED,
        &[],
        25.0,
        &RuntimeExtras::default(),
    )
    else {
        return;
    };
    held_at_the_goal(&summary, distance_at_stop);
}

/// exp2 with the payload estimated online (`[controller] estimate_payload`): the NMPC starts at the 5 kg
/// model and plans with the mass estimated from the robots' motion and their WBCs' commanded foot forces —
/// reached and held at the goal as with the fixed model (`healthy_run`'s checks); while walking the
/// estimate nearer the payload MuJoCo carries than the model, standing at the goal within 10 % of it from
/// `SETTLED_S` into the hold to the end; the summary's final estimate the last tick's.
///
/// Not within 10 % while walking: on the ticks whose forces the robot loops publish, the commanded forces
/// are 3–4 % below MuJoCo's, most of it the touchdowns' impacts, which no command has; the payload's share
/// of the feet's force is a quarter of it, so its mass comes out 5–20 % light. Measured (AMD EPYC, one
/// run, the NMPC's force weights per kilogram carried): 8.9–10.4 kg walking (from 2 s), the hold from
/// 21.2 s, within 10 % 1.2 s into it, 11.17 kg at the end; MuJoCo's min h 4.7 cm, lowest trunk 0.249 m.
/// (With the 5 kg model's weights, two runs: 8.8–10.6 kg, the hold from 20.4–20.6 s, 11.33–11.35 kg.)
#[test]
fn exp2s_heavy_payload_estimated_online() {
    /// How long into the hold at the goal the standing estimate must have come within 10 % (s).
    const SETTLED_S: f64 = 3.0;
    let extras = RuntimeExtras {
        controller_toml: "estimate_payload = true",
        ..RuntimeExtras::default()
    };
    let durations = (34.0, 30.0);
    let Some(Mission {
        summary,
        tel,
        distance_at_stop,
        ..
    }) = mission_run(
        "exp2",
        [109, 110],
        durations,
        STALE_MS_UNTESTED,
        &[],
        25.0,
        &extras,
    )
    else {
        return;
    };
    held_at_the_goal(&summary, distance_at_stop);

    let scenario = Scenario::read(&tandem_testkit::shipped_scenario("exp2")).unwrap();
    let truth = Setup::new(&scenario).unwrap().truth().unwrap().payload.mass;
    let model = scenario.controller.payload_mass;
    let hold = f(&summary["hold_t"]);
    // Every tick has its estimate (`f` refuses a missing one).
    let series: Vec<[f64; 2]> = tel
        .nmpc
        .iter()
        .map(|r| [f(&r["t"]), f(&r["payload_estimate"]["mass_kg"])])
        .collect();
    // The walk's range once the estimate has left the model (the rate limit: 5 kg/s).
    let walking = series.iter().filter(|[t, _]| (2.0..hold).contains(t));
    let (lo, hi) = walking.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), [_, m]| {
        (lo.min(*m), hi.max(*m))
    });
    let last = &tel.nmpc.last().expect("no NMPC tick")["payload_estimate"];
    let within = |m: f64| (m - truth).abs() <= 0.1 * truth;
    let since = series
        .iter()
        .rposition(|[t, m]| *t < hold || !within(*m))
        .and_then(|k| series.get(k + 1))
        .map(|p| p[0] - hold);
    eprintln!(
        "payload estimate (truth {truth} kg, model {model} kg): {lo:.2}-{hi:.2} kg walking from 2 s; within \
         10 % from {since:?} s into the hold at {hold:.2} s; at the end {last}"
    );
    for [t, m] in series.iter().filter(|[t, _]| *t < hold) {
        assert!(
            (m - truth).abs() < (model - truth).abs() || *m == model,
            "at {t} s the estimate {m} kg was farther from {truth} kg than the model"
        );
    }
    assert!(
        since.is_some_and(|s| s <= SETTLED_S),
        "standing at the goal the estimate was not within 10 % of {truth} kg from {SETTLED_S} s into the \
         hold on (from {since:?} s)"
    );
    assert_eq!(&summary["payload_estimate"], last, "{summary}");
}

/// exp1 end to end with the pose source dropped 8 s into the bridge's run (about 5 s into the walk): the
/// robots see it lost, run on leg odometry alone with a growing uncertainty and margin, and the run ends in
/// a hold (at the goal or where the uncertainty stopped it), never in a breach of MuJoCo's true margin.
/// Measured in 5 of 5 runs (AMD EPYC): hold at the goal at 18.7–19.0 s, the estimate within 2.5 cm with
/// the source and 4.5 cm after, robot 1's σ 3 mm → 5 cm, MuJoCo's min h 5.6–5.8 cm. With the former 40 ms
/// touchdown settle robot 1 faulted on a joint limit 2.5 s into the hold in 3 of 5 (the estimate's
/// vertical-velocity bias, `tandem_core::control::estimator`).
#[test]
fn a_pose_source_dropped_mid_run_ends_in_a_hold_never_in_a_breach() {
    let Some(Mission {
        summary, tel, error, ..
    }) = mission_run(
        "exp1",
        [83, 84],
        HELD_RUN_S,
        STALE_MS_UNTESTED,
        &["--pose-fault", "drop_at:8", "--fault-robot", "1"],
        50.0,
        &RuntimeExtras::default(),
    )
    else {
        return;
    };

    let lost = event_time(&tel, "pose_lost").expect("the pose source was never lost");
    // Robot 1's source is dropped, robot 2's goes on.
    assert_eq!(summary["robots"][1]["pose_lost"], 0, "{summary}");
    for (i, r) in summary["robots"].as_array().unwrap().iter().enumerate().take(1) {
        assert_eq!(r["pose_lost"], 1, "robot {}: {r}", i + 1);
        let fused = tel.wbc[i]
            .iter()
            .map(|w| f(&w["position_std_m"]))
            .fold(f64::INFINITY, f64::min);
        let last = f(&r["final_position_std_m"]);
        eprintln!(
            "robot {}: position σ {fused:.4} m with the pose source, {last:.4} m at the end",
            i + 1
        );
        assert!(
            last > 2.0 * fused,
            "robot {}: the uncertainty did not grow: {r}",
            i + 1
        );
    }
    let hold = event_time(&tel, "hold").expect("the team never held");
    eprintln!(
        "pose lost at {lost:.1} s, hold ({}) at {hold:.1} s",
        summary["hold_reason"]
    );
    let worst_before = error
        .iter()
        .filter(|p| p[0] < lost)
        .map(|p| p[1])
        .fold(0.0, f64::max);
    let worst_after = error
        .iter()
        .filter(|p| p[0] >= lost)
        .map(|p| p[1])
        .fold(0.0, f64::max);
    let dir = plot_error(
        "exp1_pose_dropped",
        &error,
        &[(lost, "pose lost"), (hold, "hold")],
    );
    eprintln!(
        "estimate error: max {worst_before:.3} m with the pose source, {worst_after:.3} m on leg odometry alone \
         (plot in {})",
        dir.display()
    );
    assert!(
        worst_before < 0.05,
        "the payload's estimate was {worst_before} m off with the pose source"
    );
    assert!(
        worst_after < 0.15,
        "the payload's estimate drifted {worst_after} m on leg odometry alone"
    );
}

/// The robot loop's period (s): the runtime's default 500 Hz.
const PERIOD_S: f64 = 0.002;

/// Robot `i`'s first loop tick that could see the fault injected at `inject_ns`: its first tick after the
/// injection; for a frozen clock (`frozen_tick`) its first tick that took a state whose clock had not moved.
/// That state reaches the loop a delivery later than the injection: measured here, the loop took it 2–6 ms
/// after its first tick past the injection (states came late, or two in one tick), and the monitor tripped
/// 6–10 ms after that; from the injection that made 10–14 ms, and 16 ms in one CI run, past the 10 ms wait
/// and the two periods this test allows.
fn first_sight<'a>(tel: &'a Telemetry, i: usize, inject_ns: f64, kind: &str) -> &'a Value {
    let after = |r: &&Value| f(&r["mono_ns"]) >= inject_ns;
    let first = if kind == "frozen_tick" {
        // Each state-taking tick with the clock of the state before it.
        let mut previous = None;
        tel.wbc[i]
            .iter()
            .filter(|r| r["states"].as_u64().unwrap_or(0) > 0)
            .find(|r| {
                let tick = r["robot_tick"].as_u64();
                std::mem::replace(&mut previous, tick) == tick && after(r)
            })
    } else {
        tel.wbc[i].iter().find(after)
    };
    let first = first.unwrap_or_else(|| panic!("{kind}: robot {} has no tick after the injection", i + 1));
    if let Some(injection) = tel.wbc[i].iter().find(after) {
        eprintln!(
            "{kind}: robot {} first sees it {:.1} ms after its first tick past the injection",
            i + 1,
            (f(&first["t"]) - f(&injection["t"])) * 1e3
        );
    }
    first
}

/// A fault injected by the bridge (`--fault FAULT@3`) into robot `robot`'s states at simulated time 3 s:
/// the team walks then, and the first obstacle is still ahead (passing it at 4–5 s, where a runtime late
/// on its plans can fall on this machine, is the exp1 run's test, not this one's).
///
/// The runtime's monitor names the fault `kind` for that robot, the other robot stops with the team;
/// asserted, each from the injection (the bridge's `mono_ns` before it wrote the state):
/// - in the runtime's clock, the fault within `detect_s` (the monitor's own wait: 0 for what one state
///   shows, the frozen clock's 10 ms, the lost counts' window) plus two periods — the state's arrival and
///   the tick that reads it — of the robot's first tick that could see it ([`first_sight`]), and both robots damping
///   within 20 ms of the fault, each in its loop's clock;
/// - on the wire (the bridge's command log), both robots' damping within `detect_s` + 20 ms, unless a
///   stall was reported in the window.
fn injected(fault: &str, robot: usize, domains: [u16; 2], kind: &str, detect_s: f64) {
    let Some(bin) = bridge_bin() else { return };
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut run = start(
        &bin,
        "exp1",
        domains,
        (7.0, 5.0),
        STALE_MS_UNTESTED,
        &[
            "--fault",
            &format!("{fault}@3"),
            "--fault-robot",
            &robot.to_string(),
        ],
    );
    let (summary, tel) = finish_runtime(&mut run, Duration::from_secs(60));
    let (_, log) = finish_bridge(&mut run, Duration::from_secs(60));
    assert_eq!(summary["records_dropped"], 0, "{summary}");
    let (i, tripped) = tel.first_fault();
    assert_eq!(i + 1, robot, "the first fault is not the injected one: {tripped}");
    assert_eq!(tripped["fault"]["what"], kind, "{tripped}");
    assert_eq!(summary["robots"][i]["fault"], kind);
    assert_eq!(summary["robots"][1 - i]["fault"], "stop");

    let inject = log
        .iter()
        .find(|e| e["event"] == "fault")
        .unwrap_or_else(|| panic!("the bridge logged no injection"));
    assert_eq!(inject["kind"], fault, "{inject}");
    let inject_ns = f(&inject["mono_ns"]);
    let first = bridge_damping(&log, inject_ns);
    let mut stalls = tel.stalls_between(inject_ns, first[0].max(first[1]));
    stalls.extend(log.iter().filter(|e| {
        e["event"] == "stall" && (inject_ns..=first[0].max(first[1]) + 0.2e9).contains(&f(&e["mono_ns"]))
    }));
    let anchor = first_sight(&tel, i, inject_ns, kind);
    let detected = f(&tripped["t"]) - f(&anchor["t"]);
    eprintln!(
        "{kind}: detected {:.1} ms after the injection (robot {robot}'s clock; the monitor waits {:.1} ms)",
        detected * 1e3,
        detect_s * 1e3
    );
    if stalls.is_empty() {
        assert!(
            (-1e-9..=detect_s + 2.0 * PERIOD_S + 1e-9).contains(&detected),
            "{kind}: detected {detected} s after the injection"
        );
    } else {
        eprintln!("{kind}: detection not asserted: stalls reported in the window: {stalls:?}");
    }
    damped_within(&tel, f(&tripped["mono_ns"]), kind);
    wire_within(kind, inject_ns, detect_s, first, &stalls);
}

#[test]
fn a_corrupted_crc_damps_the_team_within_20_ms() {
    injected("corrupt_crc", 1, [83, 84], "crc_mismatch", 0.0);
}

#[test]
fn a_nan_damps_the_team_within_20_ms() {
    injected("nan", 2, [85, 86], "non_finite", 0.0);
}

/// A robot clock that stops while its states keep coming with good checksums, at the real 10 ms threshold
/// (`safety.frozen_tick_ms`). This machine's freezes cannot trip it falsely: a frozen bridge sends no
/// states, and a frozen runtime reads the queued ones, whose clocks advance.
#[test]
fn a_frozen_robot_clock_damps_the_team() {
    injected("frozen_tick", 1, [95, 96], "frozen_tick", 0.010);
}

/// The IMU reads the trunk tilted 0.9 rad, past the 0.7 rad limit: a fall as the robot sees it.
#[test]
fn a_tilted_trunk_damps_the_team() {
    injected("tilt", 2, [97, 98], "tilt", 0.0);
}

#[test]
fn an_overheated_motor_damps_the_team() {
    injected("hot_motor", 1, [99, 100], "motor_temperature", 0.0);
}

#[test]
fn a_motor_error_damps_the_team() {
    injected("motor_error", 2, [101, 102], "motor_error", 0.0);
}

/// Motor 0 loses a packet every state: 51 lost states past the 50 a second limit, and up to twice that
/// when the monitor's one-second window restarts among them.
#[test]
fn a_motor_losing_packets_damps_the_team() {
    injected("motor_lost", 1, [103, 104], "motor_lost", 2.0 * 51.0 * PERIOD_S);
}

#[test]
fn a_low_battery_damps_the_team() {
    injected("battery_low", 2, [105, 106], "battery", 0.0);
}

/// L2 + B held on the robot's own remote, Unitree's passive-state combination.
#[test]
fn the_remotes_stop_damps_the_team() {
    injected("remote_stop", 1, [107, 108], "remote_stop", 0.0);
}

/// Waits until the runtime's NMPC has led for a while (the bridge's simulated time past `t`).
fn wait_until_sim(run: &Run, t: f64) {
    let deadline = Instant::now() + Duration::from_secs(40);
    loop {
        let log = bridge_log(&run.dir.path().join("bridge"));
        if log.iter().any(|e| e["event"] == "state" && f(&e["t"]) >= t) {
            return;
        }
        assert!(Instant::now() < deadline, "the bridge did not reach t = {t} s");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Runs until the bridge has received 100 commands of the runtime (0.2 s of its control: the stand-up),
/// kills the bridge, and returns the kill's time and when this test's own DDS reader saw each robot's
/// first damping command after it.
fn kill_bridge(run: &mut Run, domains: [u16; 2]) -> (f64, [Option<f64>; 2]) {
    // This test's own reader of the commands, the wire's witness once the bridge is gone.
    let mut observers: Vec<_> = domains
        .map(|d| {
            let p = tandem_dds::participant(d, Ipv4Addr::LOCALHOST).unwrap();
            let l = tandem_dds::RobotLink::on(&p).unwrap();
            (p, l)
        })
        .into_iter()
        .collect();
    let deadline = Instant::now() + Duration::from_secs(40);
    while bridge_log(&run.dir.path().join("bridge"))
        .iter()
        .filter(|e| e["event"] == "command" && e["applied"] == true)
        .count()
        < 100
    {
        assert!(Instant::now() < deadline, "the runtime never took control");
        std::thread::sleep(Duration::from_millis(5));
    }
    for (_, l) in observers.iter_mut() {
        while l.try_take().unwrap().is_some() {}
    }
    let kill_ns = tandem_dds::monotonic_ns() as f64;
    run.bridge.child.kill().unwrap();
    run.bridge.child.wait().unwrap();
    let mut first = [None::<f64>; 2];
    let watch = Instant::now();
    while first.iter().any(Option::is_none) && watch.elapsed() < Duration::from_secs(2) {
        for (i, (_, l)) in observers.iter_mut().enumerate() {
            while let Some(cmd) = l.try_take().unwrap() {
                let damping = cmd.damps();
                if damping && first[i].is_none() {
                    first[i] = Some(tandem_dds::monotonic_ns() as f64);
                }
            }
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    (kill_ns, first)
}

/// The kill test's stale threshold, the issue's (ms).
const STALE_MS_KILL: f64 = 10.0;

/// How far the bridge fell behind its own schedule around `at_ns` (from a quarter second before to a tenth
/// after): the largest rise of `mono_ns − t` over its `state` events there (s). The bridge catches up on a
/// lag below its stall threshold (20 ms) without logging a stall, but while it lags it publishes
/// nothing, and the runtime, which counts a state's age in its own ticks, sees a stale robot.
fn bridge_lag_around(log: &[Value], at_ns: f64) -> f64 {
    let mut low = f64::INFINITY;
    let mut rise = 0.0_f64;
    for e in log
        .iter()
        .filter(|e| e["event"] == "state" && (at_ns - 0.25e9..=at_ns + 0.1e9).contains(&f(&e["mono_ns"])))
    {
        let late = f(&e["mono_ns"]) * 1e-9 - f(&e["t"]);
        low = low.min(late);
        rise = rise.max(late - low);
    }
    rise
}

/// At the issue's 10 ms stale threshold. On this machine the simulator's freezes trip that threshold within
/// about a second of running (measured: three runs killed 1 s into the NMPC's lead all tripped it before
/// the kill, at 0.4–2.4 s), so the kill comes early, 0.2 s into the runtime's control. A run in which the
/// stale check tripped before the kill tests nothing about the kill: it is reported with the bridge's
/// stall or lag that caused it and run again, up to five times. A fault before the kill without either —
/// a stall, or a lag of the bridge's publications long enough to age a state past the threshold (the
/// threshold less the 2 ms publication period) — fails the test.
#[test]
fn killing_the_bridge_damps_the_team_within_20_ms() {
    let Some(bin) = bridge_bin() else { return };
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for attempt in 1..=5 {
        let domains = [87, 88];
        let mut run = start(&bin, "exp1", domains, (30.0, 7.0), STALE_MS_KILL, &[]);
        let (kill_ns, first) = kill_bridge(&mut run, domains);
        let (summary, tel) = finish_runtime(&mut run, Duration::from_secs(30));
        let (i, fault) = tel.first_fault();
        if f(&fault["mono_ns"]) < kill_ns {
            let log = bridge_log(&run.dir.path().join("bridge"));
            let near: Vec<&Value> = log
                .iter()
                .filter(|e| e["event"] == "stall" && (f(&e["mono_ns"]) - f(&fault["mono_ns"])).abs() < 0.25e9)
                .collect();
            let lag = bridge_lag_around(&log, f(&fault["mono_ns"]));
            assert!(
                !near.is_empty() || lag >= (STALE_MS_KILL - 2.0) * 1e-3,
                "a fault before the kill without a stall of the bridge, which lagged {:.1} ms at most: {fault}",
                lag * 1e3
            );
            eprintln!(
                "attempt {attempt}: the stale check tripped before the kill ({fault}) on the bridge's {near:?}, \
                 lag {:.1} ms",
                lag * 1e3
            );
            continue;
        }
        assert_eq!(fault["fault"]["what"], "stale_state", "{fault}");
        // The other robot's states stopped too: it sees them stale itself, or the team's stop first.
        let other = &summary["robots"][1 - i]["fault"];
        assert!(other == "stale_state" || other == "stop", "{other}");
        // In the runtime's clock: from the last state it received to damping.
        let last_state = tel.wbc[i]
            .iter()
            .rev()
            .find(|r| f(&r["t"]) < f(&fault["t"]) && r["states"].as_u64().unwrap() > 0)
            .unwrap();
        let stale_after = f(&fault["t"]) - f(&last_state["t"]);
        assert!(
            stale_after <= 0.0125,
            "stale detected only {stale_after} s after the last state"
        );
        damped_within(&tel, f(&last_state["mono_ns"]), "bridge killed");
        let first = first.map(|t| t.expect("the test's reader saw no damping command"));
        let stalls = tel.stalls_between(kill_ns, first[0].max(first[1]));
        wire_within("bridge killed", kill_ns, 0.0, first, &stalls);
        return;
    }
    panic!("five runs in a row tripped the stale check before the kill");
}

/// An operator's stop: `act` on the running runtime once the NMPC leads.
fn operator_stop(domains: [u16; 2], what: &str, reason: &str, act: impl FnOnce(&mut Run)) {
    let Some(bin) = bridge_bin() else { return };
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut run = start(&bin, "exp1", domains, (30.0, 20.0), STALE_MS_UNTESTED, &[]);
    wait_until_sim(&run, 4.0);
    act(&mut run);
    let (summary, tel) = finish_runtime(&mut run, Duration::from_secs(30));
    assert_eq!(summary["stop"], reason, "{summary}");
    // The stop reaches both loops within a tick; nothing else faulted first.
    let (_, fault) = tel.first_fault();
    assert_eq!(fault["fault"]["what"], "stop", "{fault}");
    damped_within(&tel, f(&fault["mono_ns"]), what);
    let _ = run.bridge.child.kill();
}

#[test]
fn the_keyboard_e_stop_damps_the_team() {
    operator_stop([89, 90], "e-stop", "keyboard e-stop", |run| {
        run.runtime.type_line("e")
    });
}

#[test]
fn sigint_damps_the_team_and_exits_cleanly() {
    operator_stop([91, 92], "SIGINT", "signal", |run| {
        let pid = run.runtime.child.id() as i32;
        // SAFETY: sending a signal to our own child.
        assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    });
}

/// A run with a fault injected into one of the runtime's own threads (`tandem-go2 run --inject`, see
/// `tandem_linux::inject`) on exp1, the team walking by then: the runtime's summary and log and the
/// bridge's summary and log, once both are done. The runtime must exit cleanly; a panic is allowed only as
/// the injected one.
fn runtime_fault(inject: &str, domains: [u16; 2], runtime_toml: &str) -> Option<FaultRun> {
    let bin = bridge_bin()?;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let args = ["--inject", inject];
    let extras = RuntimeExtras {
        args: &args,
        runtime_toml,
        ..RuntimeExtras::default()
    };
    let mut run = start_with(&bin, "exp1", domains, (9.0, 7.0), STALE_MS_UNTESTED, &[], &extras);
    let (status, out, err) = run.runtime.finish(Duration::from_secs(60));
    let panics = err.matches("panicked").count();
    let injected = usize::from(inject.contains(":panic@"));
    assert!(
        status.success() && panics == injected && err.matches("injected panic").count() == injected,
        "tandem-go2 ({status}, {panics} panics)\nstdout:\n{out}\nstderr:\n{err}"
    );
    let dir = run.dir.path().join("runtime");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let tel = Telemetry::read(&dir.join("run.mcap"));
    let (bridge, log) = finish_bridge(&mut run, Duration::from_secs(60));
    eprintln!("runtime summary: {summary:#}");
    assert_eq!(summary["records_dropped"], 0, "{summary}");
    Some(FaultRun {
        summary,
        tel,
        bridge,
        log,
    })
}

/// What [`runtime_fault`] gives.
struct FaultRun {
    summary: Value,
    tel: Telemetry,
    bridge: Value,
    log: Vec<Value>,
}

/// The team's event of `kind` (the first), which must exist.
fn team_event<'a>(tel: &'a Telemetry, kind: &str) -> &'a Value {
    tel.events
        .iter()
        .find(|e| e["kind"] == kind && e["robot"].is_null())
        .unwrap_or_else(|| panic!("no team event `{kind}` in {:#?}", tel.events))
}

/// Both robots' damping reached the wire (the bridge's log) within 20 ms of `fault_ns`, unless a stall was
/// reported in between; every command after it is damping.
fn wire_damped_after(tel: &Telemetry, log: &[Value], fault_ns: f64, what: &str) {
    let first = bridge_damping(log, fault_ns);
    let mut stalls = tel.stalls_between(fault_ns, first[0].max(first[1]));
    stalls.extend(log.iter().filter(|e| {
        e["event"] == "stall" && (fault_ns..=first[0].max(first[1]) + 0.2e9).contains(&f(&e["mono_ns"]))
    }));
    wire_within(what, fault_ns, 0.0, first, &stalls);
}

/// A robot loop that panics: the supervisor stops the team, the other robot damps within a tick, and the
/// dead loop's robot gets damping through its own link from its thread's guard — on the wire within
/// 20 ms, until the end. Nobody walks on with a frozen partner.
#[test]
fn a_robot_loop_that_panics_damps_the_team() {
    let Some(FaultRun {
        summary, tel, log, ..
    }) = runtime_fault("wbc-1:panic@3", [71, 72], "")
    else {
        return;
    };
    assert_eq!(summary["stop"], "supervisor", "{summary}");
    assert_eq!(summary["team_fault"], "wbc-1: panic", "{summary}");
    let died = team_event(&tel, "thread");
    assert_eq!(
        (&died["thread"], &died["what"]),
        (&"wbc-1".into(), &"panic".into())
    );
    let died_ns = f(&died["mono_ns"]);
    // Robot 2's loop, alive, damps within 20 ms of its own clock; robot 1's loop has no records past its
    // death, its damping is seen on the wire.
    let anchor = tel.wbc[1].iter().find(|r| f(&r["mono_ns"]) >= died_ns).unwrap();
    let latency = f(&tel.damping_from(1)["t"]) - f(&anchor["t"]);
    eprintln!(
        "wbc-1 panicked: robot 2 damping {:.1} ms after (its loop's clock)",
        latency * 1e3
    );
    assert!(
        (-1e-9..=DAMPING_WITHIN_S).contains(&latency),
        "robot 2 damped {latency} s after"
    );
    wire_damped_after(&tel, &log, died_ns, "wbc-1 panicked");
}

/// The NMPC's thread returning an error stops the team: both damp within 20 ms.
#[test]
fn an_nmpc_that_fails_stops_the_team() {
    let Some(FaultRun {
        summary, tel, log, ..
    }) = runtime_fault("nmpc:error@1", [73, 74], "")
    else {
        return;
    };
    assert_eq!(summary["stop"], "supervisor", "{summary}");
    assert_eq!(summary["team_fault"], "nmpc: error", "{summary}");
    let died_ns = f(&team_event(&tel, "thread")["mono_ns"]);
    damped_within(&tel, died_ns, "nmpc error");
    wire_damped_after(&tel, &log, died_ns, "nmpc error");
}

/// The NMPC stalled for a second (a solve that hangs): each robot holds a stance once its newest plan is
/// older than 3 NMPC periods, and the supervisor stops the team at the 250 ms stall limit.
#[test]
fn a_stalled_nmpc_is_held_then_stops_the_team() {
    let Some(FaultRun {
        summary, tel, log, ..
    }) = runtime_fault("nmpc:stall=1.0@1", [75, 76], "")
    else {
        return;
    };
    assert_eq!(summary["stop"], "supervisor", "{summary}");
    assert_eq!(summary["team_fault"], "nmpc: stall", "{summary}");
    let stall = team_event(&tel, "thread");
    let stall_ns = f(&stall["mono_ns"]);
    // Past the limit, and before the stall's end (the supervisor looks every 5 ms, later when this
    // machine freezes it: no tighter bound holds here).
    let silence = f(&stall["value"]);
    assert!(
        (0.25..1.0).contains(&silence),
        "stopped after {silence} s of silence"
    );
    for i in 0..2 {
        let hold = tel
            .events
            .iter()
            .find(|e| e["kind"] == "plan_use" && e["plan"] == "hold" && e["robot"] == i + 1)
            .unwrap_or_else(|| panic!("robot {} never held", i + 1));
        assert!(
            f(&hold["mono_ns"]) < stall_ns,
            "robot {} held only after the stop",
            i + 1
        );
        // The hold starts at the first tick past the bound: its age within a WBC tick of 50 ms.
        let age = f(&hold["age"]);
        assert!(
            (0.05..0.05 + 0.0025).contains(&age),
            "robot {} held at a plan age of {age} s",
            i + 1
        );
        assert!(summary["robots"][i]["plan_holds"].as_u64().unwrap() >= 1);
    }
    damped_within(&tel, stall_ns, "nmpc stall");
    wire_damped_after(&tel, &log, stall_ns, "nmpc stall");
}

/// With the stall limit set past it, the plan's own bound damps the team: a plan older than 0.5 s is not
/// stood on.
#[test]
fn a_plan_older_than_its_bound_damps_the_team() {
    let Some(FaultRun {
        summary, tel, log, ..
    }) = runtime_fault("nmpc:stall=1.5@1", [77, 78], "stall_limit_ms = 2000.0")
    else {
        return;
    };
    let (i, fault) = tel.first_fault();
    assert_eq!(fault["fault"]["what"], "plan_stale", "{fault}");
    let age = f(&fault["fault"]["value"]);
    assert!(
        (0.5..0.5 + 0.0025).contains(&age),
        "damped at a plan age of {age} s"
    );
    assert_eq!(summary["robots"][1 - i]["fault"], "stop", "{summary}");
    damped_within(&tel, f(&fault["mono_ns"]), "plan stale");
    wire_damped_after(&tel, &log, f(&fault["mono_ns"]), "plan stale");
}

/// Solves that fail (the NMPC handed a state with a NaN from 1 s into its lead, which it refuses): the
/// first two hold the last good forces, the third in a row stops the team.
#[test]
fn failed_solves_stop_the_team() {
    let Some(FaultRun {
        summary, tel, log, ..
    }) = runtime_fault("nmpc:fail-solves@1", [79, 80], "")
    else {
        return;
    };
    assert_eq!(summary["stop"], "nmpc fault", "{summary}");
    assert_eq!(summary["team_fault"], "solve_failures", "{summary}");
    assert_eq!(summary["status_counts"]["invalid_input"], 3, "{summary}");
    let fault = team_event(&tel, "fault");
    assert_eq!(f(&fault["fault"]["value"]), 3.0, "{fault}");
    damped_within(&tel, f(&fault["mono_ns"]), "failed solves");
    wire_damped_after(&tel, &log, f(&fault["mono_ns"]), "failed solves");
}

/// A NaN feed-forward torque (which the torque limiter's `clamp` passes through) is caught by the last
/// check before the wire: the robot faults by name, damping goes out instead, and no bad command reaches
/// the robot.
#[test]
fn a_nan_torque_never_reaches_the_wire() {
    let Some(FaultRun {
        summary,
        tel,
        bridge,
        log,
    }) = runtime_fault("wbc-2:nan-torque@3", [69, 70], "")
    else {
        return;
    };
    let (i, fault) = tel.first_fault();
    assert_eq!(
        (i, &fault["fault"]["what"]),
        (1, &"command_non_finite".into()),
        "{fault}"
    );
    assert_eq!(fault["fault"]["joint"], 0, "{fault}");
    assert_eq!(summary["robots"][0]["fault"], "stop", "{summary}");
    let bad = log
        .iter()
        .filter(|e| e["event"] == "command" && e["finite"] == false)
        .count();
    assert_eq!(bad, 0, "non-finite commands reached the bridge");
    assert_eq!(bridge["robots"][1]["commands_bad"], 0, "{bridge}");
    damped_within(&tel, f(&fault["mono_ns"]), "nan torque");
    wire_damped_after(&tel, &log, f(&fault["mono_ns"]), "nan torque");
}
