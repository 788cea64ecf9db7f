//! Helpers shared by the NMPC test files (`nmpc_vs_ipopt`, `alloc_free`, `nmpc_properties`): where the
//! workspace, the shipped instance and the Python reference tools are, and the `tandem-sim` binary.
//!
//! Each test file compiles its own copy of this module and uses only part of it.
#![allow(dead_code)]

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use tandem_core::math::max_or_nan;
use tandem_core::model::problem::Problem;
use tandem_core::nmpc::{Nmpc, Options};
use tandem_mission::instance::load_problem;

/// What to do when the Python reference tools are missing.
pub const VENV_HINT: &str = "the Python reference tools need the virtual environment at .venv: run \
                             `bash tools/setup-venv.sh` in the workspace root (CI does)";

pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ lives inside the workspace")
        .to_path_buf()
}

/// The instance shipped with the host crate.
pub fn standstill_path() -> PathBuf {
    workspace_root().join("host-sim/tests/data/standstill.json")
}

pub fn standstill() -> Problem {
    let path = standstill_path();
    load_problem(&path).unwrap_or_else(|e| panic!("cannot load {}: {e:#}", path.display()))
}

/// The solver with an iteration cap, on the heap (its workspace is a few hundred kilobytes).
pub fn solver(max_iter: usize) -> Box<Nmpc> {
    Box::new(Nmpc::new(Options {
        max_iter,
        ..Options::default()
    }))
}

/// `.venv/bin/python`, or a failure saying how to create it.
pub fn venv_python() -> PathBuf {
    let python = workspace_root().join(".venv/bin/python");
    assert!(python.is_file(), "{} is missing; {VENV_HINT}", python.display());
    python
}

/// Runs `tools/make_instances.py --out DIR --count COUNT --seed SEED`; returns the instance paths in order.
///
/// The model block is taken from the shipped `host-sim/tests/data/standstill.json`: the script's default
/// (`../shared/instances/standstill.json`, the same file) lies outside the repository.
pub fn make_instances(dir: &Path, seed: u64, count: usize) -> Vec<PathBuf> {
    let python = venv_python();
    let root = workspace_root();
    let out = Command::new(&python)
        .arg(root.join("tools/make_instances.py"))
        .arg("--out")
        .arg(dir)
        .args(["--count", &count.to_string(), "--seed", &seed.to_string()])
        .arg("--model-from")
        .arg(standstill_path())
        .current_dir(&root)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {} ({e}); {VENV_HINT}", python.display()));
    assert!(
        out.status.success(),
        "make_instances.py failed ({}):\n{}\n{}\n({VENV_HINT})",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let paths: Vec<PathBuf> = (0..count)
        .map(|i| dir.join(format!("random_{i:03}.json")))
        .collect();
    for p in &paths {
        assert!(p.is_file(), "make_instances.py did not write {}", p.display());
    }
    paths
}

/// Largest absolute entry-wise difference of two equally shaped tables (NaN if any difference is).
pub fn max_abs_diff<const M: usize>(a: &[[f64; M]], b: &[[f64; M]]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .flatten()
        .zip(b.iter().flatten())
        .fold(0.0, |m, (x, y)| max_or_nan(m, (x - y).abs()))
}

/// The `tandem-sim` executable, built once per test binary with cargo (integration tests of another
/// package get no `CARGO_BIN_EXE_*`). `cargo test` does not hold the build lock while tests run, so this
/// builds into the workspace's own target directory and reuses its artifacts.
pub fn tandem_sim_exe() -> PathBuf {
    static EXE: OnceLock<PathBuf> = OnceLock::new();
    EXE.get_or_init(build_tandem_sim).clone()
}

fn build_tandem_sim() -> PathBuf {
    const TIMEOUT: Duration = Duration::from_secs(900);
    let root = workspace_root();
    let logs = tempfile::tempdir().expect("temp dir");
    let (out_path, err_path) = (logs.path().join("stdout"), logs.path().join("stderr"));
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut child = Command::new(cargo)
        .args([
            "build",
            "-p",
            "tandem-sim",
            "--bin",
            "tandem-sim",
            "--profile",
            "test",
            "--message-format=json-render-diagnostics",
        ])
        .current_dir(&root)
        .stdin(Stdio::null())
        .stdout(File::create(&out_path).expect("log file"))
        .stderr(File::create(&err_path).expect("log file"))
        .spawn()
        .expect("run cargo build -p tandem-sim");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for cargo") {
            break s;
        }
        if t0.elapsed() > TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "cargo build -p tandem-sim did not finish in {TIMEOUT:?}:\n{}",
                std::fs::read_to_string(&err_path).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let stdout = std::fs::read_to_string(&out_path).unwrap_or_default();
    assert!(
        status.success(),
        "cargo build -p tandem-sim failed ({status}):\n{}",
        std::fs::read_to_string(&err_path).unwrap_or_default()
    );
    stdout
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|m| m["reason"] == "compiler-artifact" && m["target"]["name"] == "tandem-sim")
        .filter_map(|m| m["executable"].as_str().map(PathBuf::from))
        .next_back()
        .expect("cargo reported no tandem-sim executable")
}
