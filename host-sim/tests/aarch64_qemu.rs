//! The Go2's onboard computer class: `tandem-sim` built for `aarch64-unknown-linux-gnu` (tools/test-all.sh
//! builds it and names it by `TANDEM_SIM_AARCH64`), run under `qemu-aarch64` against this host's build.
//! Both take the portable dense products (`--simd portable`), the arithmetic every target has, so they must
//! agree bit for bit: the solve's result file, and the closed loop's summary and log, in every key but the
//! wall-clock ones.
//!
//! Without the build the tests skip, unless `CI_REQUIRE_PIN=1`.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use tandem_testkit::{file_from_env, root, shipped_scenario};

/// Keys whose values are wall-clock measurements: they differ between any two runs.
const WALL_CLOCK: [&str; 6] = [
    "solve_ms",
    "solve_ms_median",
    "solve_ms_p99",
    "solve_ms_max",
    "wall_s",
    "realtime_factor",
];

fn aarch64_bin() -> Option<PathBuf> {
    file_from_env(
        "TANDEM_SIM_AARCH64",
        "a tandem-sim built for aarch64-unknown-linux-gnu",
    )
}

/// Runs `tandem-sim args` natively (`None`) or the aarch64 build under qemu-user.
fn tandem_sim(arm: Option<&Path>, args: &[&str]) {
    let mut cmd = match arm {
        None => Command::new(env!("CARGO_BIN_EXE_tandem-sim")),
        Some(bin) => {
            let mut c = Command::new("qemu-aarch64");
            c.args(["-L", "/usr/aarch64-linux-gnu"]).arg(bin);
            c
        }
    };
    let out = cmd
        .current_dir(root())
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot start tandem-sim {args:?} ({arm:?}): {e}"));
    assert!(
        out.status.success(),
        "tandem-sim {args:?} ({arm:?}) failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `v` without the [`WALL_CLOCK`] keys, at any depth.
fn without_wall_clock(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| !WALL_CLOCK.contains(&k.as_str()))
                .map(|(k, v)| (k.clone(), without_wall_clock(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(without_wall_clock).collect()),
        other => other.clone(),
    }
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The JSON lines of `path`, each without its wall-clock keys.
fn read_lines(path: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .map(|l| without_wall_clock(&serde_json::from_str(l).unwrap()))
        .collect()
}

#[test]
fn solves_equal_the_x86_64_ones_bit_for_bit() {
    let Some(arm) = aarch64_bin() else { return };
    let dir = tempfile::tempdir().unwrap();
    for instance in [
        "tests/benches/data/random_001.json",
        "tests/benches/data/random_003.json",
    ] {
        let files: [PathBuf; 2] = ["x86_64", "aarch64"].map(|a| dir.path().join(format!("{a}.json")));
        for (bin, file) in [None, Some(arm.as_path())].into_iter().zip(&files) {
            let file = file.to_str().unwrap();
            tandem_sim(bin, &["solve", instance, "--simd", "portable", "--json", file]);
        }
        let [x86, aarch64] = files.map(|f| without_wall_clock(&read_json(&f)));
        assert_eq!(x86, aarch64, "{instance}: the result files differ");
    }
}

#[test]
fn the_closed_loop_equals_the_x86_64_one_bit_for_bit() {
    let Some(arm) = aarch64_bin() else { return };
    let dir = tempfile::tempdir().unwrap();
    let scenario = shipped_scenario("exp1");
    let scenario = scenario.to_str().unwrap();
    let outs: [PathBuf; 2] = ["x86_64", "aarch64"].map(|a| dir.path().join(a));
    for (bin, out) in [None, Some(arm.as_path())].into_iter().zip(&outs) {
        let out = out.to_str().unwrap();
        let args = [
            "run",
            scenario,
            "--no-plots",
            "--quiet",
            "--simd",
            "portable",
            "--out",
            out,
        ];
        tandem_sim(bin, &args);
    }
    let [x86, aarch64] = outs
        .clone()
        .map(|o| without_wall_clock(&read_json(&o.join("summary.json"))));
    assert_eq!(x86["reached_goal"], true, "{x86}");
    assert_eq!(x86, aarch64, "the summaries differ");
    let [x86, aarch64] = outs.map(|o| read_lines(&o.join("steps.jsonl")));
    assert!(x86.len() > 1000, "{} log lines", x86.len());
    assert_eq!(x86.len(), aarch64.len());
    for (i, (a, b)) in x86.iter().zip(&aarch64).enumerate() {
        assert_eq!(a, b, "log line {i} differs");
    }
}
