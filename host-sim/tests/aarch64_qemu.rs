//! The Go2's onboard computer class: `tandem-sim` built for `aarch64-unknown-linux-gnu` (tools/test-all.sh
//! builds it and names it by `TANDEM_SIM_AARCH64`), run under `qemu-aarch64` against this host's build.
//! Both take the portable dense products (`--simd portable`), the arithmetic every target has, so they must
//! agree bit for bit: the solve's result file, and the closed loop's summary and log, in every key but the
//! wall-clock ones.
//!
//! Without the build the tests skip, unless `CI_REQUIRE_PIN=1`.

use std::ffi::OsStr;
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

/// `qemu-aarch64` running the aarch64 build `bin`, with `options` for QEMU itself.
fn under_qemu(bin: &Path, options: &[&OsStr]) -> Command {
    let mut c = Command::new("qemu-aarch64");
    c.args(["-L", "/usr/aarch64-linux-gnu"]).args(options).arg(bin);
    c
}

/// Runs `tandem-sim args` natively (`None`) or the aarch64 build under qemu-user; its standard output.
fn tandem_sim(arm: Option<&Path>, args: &[&str]) -> String {
    let cmd = match arm {
        None => Command::new(env!("CARGO_BIN_EXE_tandem-sim")),
        Some(bin) => under_qemu(bin, &[]),
    };
    output(cmd, args)
}

/// Runs `cmd args` in the workspace; its standard output, or a panic with its standard error.
fn output(mut cmd: Command, args: &[&str]) -> String {
    let out = cmd
        .current_dir(root())
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot start {cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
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

/// tools/qemu-insn-count.c built into `dir` with the host's gcc: a QEMU plugin that prints the guest
/// instructions executed.
fn instruction_counter(dir: &Path) -> PathBuf {
    let plugin = dir.join("libinsn.so");
    let source = root().join("tools/qemu-insn-count.c");
    let status = Command::new("gcc")
        .args(["-shared", "-fPIC", "-O2", "-o"])
        .args([&plugin, &source])
        .status()
        .unwrap_or_else(|e| panic!("cannot run gcc for {}: {e}", source.display()));
    assert!(status.success(), "gcc failed on {}", source.display());
    plugin
}

/// The guest instructions the aarch64 `tandem-sim args` executes (the plugin's count, on QEMU's log), and
/// its standard output.
fn counted(arm: &Path, plugin: &Path, args: &[&str]) -> (u64, String) {
    let log = tempfile::NamedTempFile::new().unwrap();
    let options = [
        OsStr::new("-plugin"),
        plugin.as_os_str(),
        OsStr::new("-d"),
        OsStr::new("plugin"),
        OsStr::new("-D"),
        log.path().as_os_str(),
    ];
    let out = output(under_qemu(arm, &options), args);
    let text = std::fs::read_to_string(log.path()).unwrap();
    let n = text
        .lines()
        .find_map(|l| l.strip_prefix("insns ")?.parse().ok())
        .unwrap_or_else(|| panic!("no instruction count on QEMU's log: {text}"));
    (n, out)
}

/// The number after `key` in `text` (` iterations 10`).
fn number_after(text: &str, key: &str) -> u64 {
    text.split_once(key)
        .and_then(|(_, rest)| rest.split_whitespace().next()?.parse().ok())
        .unwrap_or_else(|| panic!("no `{key}` in {text}"))
}

/// The iterations of each warm cycle, from `solve --closed-loop`'s `iterations [9, 6, …]`.
fn cycle_iterations(text: &str) -> Vec<u64> {
    let list = text
        .split_once("warm cycles: iterations [")
        .and_then(|(_, rest)| rest.split_once(']'))
        .unwrap_or_else(|| panic!("no cycle iterations in {text}"))
        .0;
    list.split(", ").map(|n| n.parse().unwrap()).collect()
}

/// Instructions per interior-point iteration on aarch64, counted under qemu-user by a TCG plugin
/// (tools/qemu-insn-count.c) as differences between two runs that differ by whole solves, so the
/// program's start, its file reading and its output cancel: one cold solve is `--repeat 2` less
/// `--repeat 1`, ten warm cycles (shift, warm start, solve, as the controller's tick) are `--closed-loop 20`
/// less `--closed-loop 10`. Prints the figures for the README's Cortex-A76 projection.
///
/// What is checked: the count repeats (the same run counted twice agrees to 1e-5: only the timing
/// statistics' sort depends on the clock), and a cold and a warm iteration cost the same within 25 % —
/// both are one factorization of the same problem's KKT system; a difference that picked up work outside
/// the solves (start-up, output) would show as a larger gap.
#[test]
fn instructions_per_iteration_are_counted() {
    let Some(arm) = aarch64_bin() else { return };
    let dir = tempfile::tempdir().unwrap();
    let plugin = instruction_counter(dir.path());
    let instance = "tests/benches/data/random_001.json";
    let solve = |extra: &[&str]| {
        let args: Vec<&str> = ["solve", instance, "--simd", "portable"]
            .iter()
            .chain(extra)
            .copied()
            .collect();
        counted(&arm, &plugin, &args)
    };
    let (one, _) = solve(&["--repeat", "1"]);
    let (two, out) = solve(&["--repeat", "2"]);
    let cold_iterations = number_after(&out, " iterations ");
    let (ten, _) = solve(&["--closed-loop", "10"]);
    let (ten_again, _) = solve(&["--closed-loop", "10"]);
    let (twenty, out) = solve(&["--closed-loop", "20"]);
    let warm = cycle_iterations(&out);
    assert_eq!(warm.len(), 20, "{out}");
    let warm_iterations: u64 = warm[10..].iter().sum();

    let spread = ten.abs_diff(ten_again) as f64 / ten as f64;
    assert!(
        spread < 1e-5,
        "the same run counted {ten} and {ten_again} instructions"
    );
    assert!(two > one && twenty > ten, "{one} {two} {ten} {twenty}");
    let cold = (two - one) as f64;
    let per_cold = cold / cold_iterations as f64;
    let per_warm = (twenty - ten) as f64 / warm_iterations as f64;
    println!(
        "aarch64 ({instance}, portable products), instructions counted under qemu-aarch64:\n  \
         cold solve: {:.2} M in {cold_iterations} iterations, {:.3} M per iteration\n  \
         warm cycles 11-20: {:.2} M in {warm_iterations} iterations ({:?}), {:.3} M per iteration\n  \
         the program's start and output (--repeat 1 less one solve): {:.2} M",
        cold * 1e-6,
        per_cold * 1e-6,
        (twenty - ten) as f64 * 1e-6,
        &warm[10..],
        per_warm * 1e-6,
        (one as f64 - cold) * 1e-6,
    );
    let gap = (per_cold - per_warm).abs() / per_cold.min(per_warm);
    assert!(
        gap < 0.25,
        "a cold iteration counts {per_cold:.0} instructions and a warm one {per_warm:.0}"
    );
}
