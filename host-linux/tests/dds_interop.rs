//! `tandem-go2 echo` against a CycloneDDS peer (tools/go2_dds_peer.py, Python cyclonedds) on loopback only:
//! the peer publishes seeded random `LowState_` on `rt/lowstate`, tandem-go2 prints them and answers each
//! with a damping `LowCmd_` on `rt/lowcmd`, which the peer checks with its own CRC routine.
//!
//! Needs the project venv (tools/setup-venv.sh); without it the test skips, unless `CI_REQUIRE_PIN=1`.

use std::process::Command;
use std::time::{Duration, Instant};
use tandem_testkit::{cyclone_loopback, venv_python, Proc};

use serde_json::Value;
use tandem_core::wire::go2::{LowCmd, HEAD, LEVEL_LOW, MODE_SERVO, POS_STOP_F};

const COUNT: usize = 10;
const DEADLINE: Duration = Duration::from_secs(30);

/// Waits for both children by the test's own clock; kills both and fails at the deadline or when one fails.
fn wait_both(procs: &mut [Proc; 2], start: Instant) -> [(String, String); 2] {
    let mut done = [false, false];
    while !(done[0] && done[1]) {
        for (i, p) in procs.iter_mut().enumerate() {
            if done[i] {
                continue;
            }
            if let Some(status) = p.child.try_wait().unwrap() {
                done[i] = true;
                if !status.success() {
                    let name = p.name;
                    let (out, err) = p.output();
                    for q in procs.iter_mut() {
                        let _ = q.child.kill();
                    }
                    panic!(
                        "{name} failed ({status}) after {:?}\nstdout:\n{out}\nstderr:\n{err}",
                        start.elapsed()
                    );
                }
            }
        }
        if start.elapsed() > DEADLINE {
            let mut report = String::new();
            for p in procs.iter_mut() {
                let _ = p.child.kill();
                let _ = p.child.wait();
                let (out, err) = p.output();
                report += &format!("--- {}\nstdout:\n{out}\nstderr:\n{err}\n", p.name);
            }
            panic!("no result within {DEADLINE:?}\n{report}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    [procs[0].output(), procs[1].output()]
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(f)
        .collect()
}

#[test]
fn echo_interoperates_with_cyclonedds_on_loopback() {
    let Some(python) = venv_python("cyclonedds.domain") else {
        return;
    };
    // This test's own domain: the workspace's DDS tests each keep to theirs (60s, 70s, 80s–90s).
    let domain = 69;
    let start = Instant::now();

    let mut echo = Command::new(env!("CARGO_BIN_EXE_tandem-go2"));
    echo.args([
        "echo",
        "--domain",
        &domain.to_string(),
        "--count",
        &COUNT.to_string(),
        "--timeout-s",
        "25",
    ]);
    let mut peer = Command::new(&python);
    peer.arg(tandem_testkit::root().join("tools/go2_dds_peer.py"))
        .args(["--domain", &domain.to_string(), "--count", &COUNT.to_string()])
        .args(["--seed", "7", "--timeout-s", "25"])
        .env("CYCLONEDDS_URI", cyclone_loopback());
    let mut procs = [
        Proc::spawn("tandem-go2 echo", echo),
        Proc::spawn("go2_dds_peer.py", peer),
    ];
    let [(echo_out, echo_err), (peer_out, peer_err)] = wait_both(&mut procs, start);
    eprintln!(
        "domain {domain}: both done after {:?}\n{echo_err}{peer_err}",
        start.elapsed()
    );

    // What tandem-go2 received equals what the peer sent, CRC included.
    let printed: Vec<Value> = echo_out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let summary: Value = serde_json::from_str(peer_out.trim()).unwrap();
    let sent = summary["states"].as_array().unwrap();
    assert_eq!(summary["sent"], COUNT);
    assert_eq!(
        printed.len(),
        COUNT,
        "tandem-go2 printed {} states",
        printed.len()
    );
    for (got, want) in printed.iter().zip(sent) {
        assert_eq!(got["crc_ok"], true, "tandem-go2 rejected the CRC of {got}");
        assert_eq!(got["tick"], want["tick"]);
        assert_eq!(got["crc"], want["crc"]);
        assert_eq!(got["head"], want["head"]);
        assert_eq!(got["level_flag"], want["level_flag"]);
        let motors = want["motor_state"].as_array().unwrap();
        assert_eq!(motors.len(), 20);
        for key in ["q", "dq", "tau_est"] {
            let want: Vec<f64> = motors.iter().map(|m| f(&m[key])).collect();
            assert_eq!(floats(&got[key]), want, "motor {key} of tick {}", got["tick"]);
        }
        for key in ["quaternion", "gyroscope", "accelerometer"] {
            assert_eq!(floats(&got[key]), floats(&want["imu_state"][key]), "imu {key}");
        }
        assert_eq!(got["foot_force"], want["foot_force"]);
        assert_eq!(f(&got["power_v"]), f(&want["power_v"]));
        assert_eq!(got["soc"], want["bms_state"]["soc"]);
    }

    // The peer received one damping command per state, with CRCs its own routine accepts.
    let mut expected = LowCmd {
        head: HEAD,
        level_flag: LEVEL_LOW,
        ..LowCmd::default()
    };
    for m in &mut expected.motor_cmd {
        (m.mode, m.q, m.dq, m.kp, m.kd, m.tau) = (MODE_SERVO, POS_STOP_F, 0.0, 0.0, 2.0, 0.0);
    }
    expected.set_crc();
    assert_eq!(summary["received"], COUNT);
    assert_eq!(summary["crc_ok"], COUNT);
    let cmds = summary["cmds"].as_array().unwrap();
    assert_eq!(cmds.len(), COUNT);
    for cmd in cmds {
        assert_eq!(cmd["head"], serde_json::json!(HEAD));
        assert_eq!(cmd["level_flag"], LEVEL_LOW);
        assert_eq!(cmd["crc"], expected.crc);
        let motors = cmd["motor_cmd"].as_array().unwrap();
        assert_eq!(motors.len(), 20);
        for m in motors {
            assert_eq!(m["mode"], MODE_SERVO);
            assert_eq!(f(&m["q"]), f64::from(POS_STOP_F));
            assert_eq!(f(&m["dq"]), 0.0);
            assert_eq!((f(&m["kp"]), f(&m["kd"]), f(&m["tau"])), (0.0, 2.0, 0.0));
        }
    }
}
