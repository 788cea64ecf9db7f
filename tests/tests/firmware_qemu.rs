//! The firmware smoke run: build `tandem-firmware` for `thumbv7em-none-eabihf`, run it under
//! `qemu-system-arm` (machine `mps2-an386`, Cortex-M4F, semihosting), and compare every number it prints
//! with the same computation done here on the host.
//!
//! Needs the Rust target and QEMU; without them the test fails and says how to install them:
//! `rustup target add thumbv7em-none-eabihf` and `apt-get install -y qemu-system-arm`.

use std::collections::HashSet;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tandem_firmware::REPORT_VALUES;

const TARGET: &str = "thumbv7em-none-eabihf";
const QEMU: &str = "qemu-system-arm";
const QEMU_TIMEOUT: Duration = Duration::from_secs(120);
/// Relative tolerance between firmware and host values (exactly equal values, zeros included, always pass).
const REL_TOL: f64 = 1e-12;

const INSTALL_HINT: &str = "install the firmware toolchain with `rustup target add thumbv7em-none-eabihf` \
                            and `apt-get install -y qemu-system-arm` (CI does both)";

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ lives inside the workspace")
        .to_path_buf()
}

/// Fails unless the bare-metal target's standard library is installed for the active toolchain.
fn require_target() {
    let out = Command::new("rustc")
        .args(["--print", "sysroot"])
        .current_dir(workspace_root())
        .output()
        .unwrap_or_else(|e| panic!("cannot run rustc ({e}); {INSTALL_HINT}"));
    let sysroot = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let lib = Path::new(&sysroot).join("lib/rustlib").join(TARGET).join("lib");
    assert!(
        lib.is_dir(),
        "Rust target {TARGET} is not installed ({} missing); {INSTALL_HINT}",
        lib.display()
    );
}

fn require_qemu() {
    match Command::new(QEMU).arg("--version").output() {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!("`{QEMU} --version` failed ({}); {INSTALL_HINT}", o.status),
        Err(e) => panic!("cannot run {QEMU} ({e}); {INSTALL_HINT}"),
    }
}

/// Builds the firmware in its own target dir (the outer `cargo test` holds the lock of the usual one) and
/// returns the ELF's path.
fn build_firmware() -> PathBuf {
    let root = workspace_root();
    let target_dir = root.join("target").join("firmware");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.args(["build", "--release", "-p", "tandem-firmware", "--target", TARGET])
        .current_dir(&root)
        .env("CARGO_TARGET_DIR", &target_dir);
    // A RUSTFLAGS variable would replace the target's rustflags from .cargo/config.toml, and with them the
    // `-Tlink.x` the firmware needs to link.
    if std::env::var_os("RUSTFLAGS").is_some() {
        eprintln!("note: RUSTFLAGS is ignored for the firmware build (it would drop -Tlink.x)");
        cmd.env_remove("RUSTFLAGS");
    }
    let out = cmd.output().expect("run cargo build for the firmware");
    assert!(
        out.status.success(),
        "firmware build failed ({}):\n{}\nIf the target is missing: {INSTALL_HINT}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let elf = target_dir.join(TARGET).join("release").join("tandem-firmware");
    assert!(elf.is_file(), "no firmware ELF at {}", elf.display());
    elf
}

/// Runs the ELF under QEMU; returns stdout, stderr and the exit code. Kills QEMU after [`QEMU_TIMEOUT`].
fn run_qemu(elf: &Path) -> (String, String, Option<i32>) {
    let mut child = Command::new(QEMU)
        .args(["-cpu", "cortex-m4", "-machine", "mps2-an386", "-nographic"])
        .args(["-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {QEMU} ({e}); {INSTALL_HINT}"));
    let drain = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut s = Vec::new();
            let _ = r.read_to_end(&mut s);
            String::from_utf8_lossy(&s).into_owned()
        })
    };
    let out = drain(Box::new(child.stdout.take().expect("piped stdout")));
    let err = drain(Box::new(child.stderr.take().expect("piped stderr")));
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for qemu") {
            break s;
        }
        if start.elapsed() > QEMU_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            let partial = out.join().unwrap_or_default();
            panic!(
                "qemu did not exit within {QEMU_TIMEOUT:?}; killed. Output so far ({} lines):\n{}",
                partial.lines().count(),
                partial.lines().rev().take(20).collect::<Vec<_>>().join("\n")
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    (
        out.join().expect("stdout reader"),
        err.join().expect("stderr reader"),
        status.code(),
    )
}

/// `label = value` lines; `#` lines are comments; anything else is an error.
fn parse_report(text: &str, source: &str) -> Vec<(String, f64)> {
    let mut values = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim_end_matches('\r');
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (label, value) = line
            .split_once(" = ")
            .unwrap_or_else(|| panic!("{source} line {}: not `label = value`: {line:?}", n + 1));
        let v: f64 = value
            .parse()
            .unwrap_or_else(|e| panic!("{source} line {}: bad number {value:?}: {e}", n + 1));
        values.push((label.to_string(), v));
    }
    values
}

#[test]
fn firmware_under_qemu_matches_host() {
    require_target();
    require_qemu();
    let t0 = Instant::now();
    let elf = build_firmware();
    let t_build = t0.elapsed();
    let t1 = Instant::now();
    let (stdout, stderr, code) = run_qemu(&elf);
    let t_run = t1.elapsed();
    assert_eq!(
        code,
        Some(0),
        "firmware under qemu exited with {code:?}\nstderr:\n{stderr}\nstdout tail:\n{}",
        stdout.lines().rev().take(10).collect::<Vec<_>>().join("\n")
    );
    assert!(
        stdout.lines().any(|l| l == "# done"),
        "firmware output lacks its `# done` line"
    );

    let mut host_text = String::new();
    tandem_firmware::write_report(&mut host_text).expect("host report");
    let host = parse_report(&host_text, "host report");
    let fw = parse_report(&stdout, "firmware output");

    assert_eq!(REPORT_VALUES, 36 + 36 * 70 + 10);
    assert_eq!(host.len(), REPORT_VALUES, "host report count");
    assert_eq!(
        fw.len(),
        REPORT_VALUES,
        "firmware printed {} numbers, expected {REPORT_VALUES}",
        fw.len()
    );
    let labels: HashSet<&str> = fw.iter().map(|(l, _)| l.as_str()).collect();
    assert_eq!(labels.len(), fw.len(), "duplicate labels in the firmware output");

    let c = compare(&host, &fw);
    let stack = stdout
        .lines()
        .find(|l| l.starts_with("# stack_high_water_bytes"))
        .unwrap_or("# stack: n/a");
    eprintln!(
        "firmware smoke: {} values compared, {} not bit-identical, max rel diff {:e} {}; build {t_build:.1?}, \
         qemu {t_run:.2?}; {}",
        fw.len(),
        c.bit_diff,
        c.max_rel,
        c.worst,
        stack.trim_start_matches("# ")
    );
    assert!(
        c.failures.is_empty(),
        "{} of {} values differ by more than {REL_TOL:e} relative:\n{}",
        c.failures.len(),
        fw.len(),
        c.failures.join("\n")
    );
}

/// The outcome of comparing two parsed reports value by value.
struct Comparison {
    /// Values whose bits differ (`0.0` vs `-0.0` included).
    bit_diff: usize,
    /// Largest `|h − f| / max(|h|, |f|)` over values that are not equal.
    max_rel: f64,
    worst: String,
    /// Values outside [`REL_TOL`]: `|h − f| > REL_TOL · max(|h|, |f|)`, so a zero must match exactly.
    failures: Vec<String>,
}

fn compare(host: &[(String, f64)], fw: &[(String, f64)]) -> Comparison {
    let mut c = Comparison {
        bit_diff: 0,
        max_rel: 0.0,
        worst: String::new(),
        failures: Vec::new(),
    };
    assert_eq!(host.len(), fw.len(), "report lengths differ");
    for ((lh, h), (lf, f)) in host.iter().zip(fw) {
        assert_eq!(lh, lf, "labels out of step");
        assert!(
            h.is_finite() && f.is_finite(),
            "{lh}: non-finite value (host {h:e}, firmware {f:e})"
        );
        if h.to_bits() != f.to_bits() {
            c.bit_diff += 1;
        }
        if h == f {
            continue;
        }
        let rel = (h - f).abs() / h.abs().max(f.abs());
        if rel > c.max_rel {
            c.max_rel = rel;
            c.worst = format!("({lh}: host {h:e}, firmware {f:e})");
        }
        if rel > REL_TOL {
            c.failures
                .push(format!("{lh}: host {h:e}, firmware {f:e}, rel {rel:e}"));
        }
    }
    c
}

/// The comparison is not vacuous: a value off by 1e-11 relative, or a zero that is not exactly zero, fails;
/// a last-bit difference passes but is counted.
#[test]
fn comparison_catches_perturbed_values() {
    let mut host_text = String::new();
    tandem_firmware::write_report(&mut host_text).expect("host report");
    let host = parse_report(&host_text, "host report");
    let same = compare(&host, &host);
    assert_eq!((same.bit_diff, same.max_rel, same.failures.len()), (0, 0.0, 0));

    let mut fw = host.clone();
    let k = fw
        .iter()
        .position(|(_, v)| v.abs() > 1.0)
        .expect("a value above 1");
    fw[k].1 *= 1.0 + 1e-11;
    let z = fw
        .iter()
        .position(|(_, v)| *v == 0.0)
        .expect("a zero (swing-foot Jacobian column)");
    fw[z].1 = 1e-300;
    let ulp = fw
        .iter()
        .position(|(_, v)| v.abs() > 1e-3 && v.abs() < 1.0)
        .expect("a value below 1");
    fw[ulp].1 = f64::from_bits(fw[ulp].1.to_bits() + 1);
    let c = compare(&host, &fw);
    assert_eq!(c.bit_diff, 3);
    assert_eq!(c.failures.len(), 2, "{:?}", c.failures);
    let (first, second) = (&fw[k.min(z)].0, &fw[k.max(z)].0);
    assert!(
        c.failures[0].starts_with(&format!("{first}:")),
        "{:?}",
        c.failures
    );
    assert!(
        c.failures[1].starts_with(&format!("{second}:")),
        "{:?}",
        c.failures
    );
    assert!(c.max_rel > 0.9, "the 1e-300 vs 0 entry has relative difference 1");
}
