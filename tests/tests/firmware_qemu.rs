//! The firmware smoke run: build `tandem-firmware` for `thumbv7em-none-eabihf`, run it under
//! `qemu-system-arm` (machine `mps2-an386`, Cortex-M4F, semihosting), and compare every number it prints
//! with the same computation done here on the host.
//!
//! Then the whole controller on a Cortex-M7 (`mps2-an500`): exp1's first ticks against the host, and the
//! hardware-in-the-loop runs of `tandem-sim run --controller firmware` (the `tandem-hil` firmware) against
//! the in-process controller, on a clean link and on a faulty one.
//!
//! Needs the Rust target and QEMU; without them the test fails and says how to install them:
//! `rustup target add thumbv7em-none-eabihf` and `apt-get install -y qemu-system-arm`.

use std::collections::HashSet;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tandem_firmware::REPORT_VALUES;

mod common;
use common::{tandem_sim_exe, workspace_root};

const TARGET: &str = "thumbv7em-none-eabihf";
const QEMU: &str = "qemu-system-arm";
const QEMU_TIMEOUT: Duration = Duration::from_secs(120);
/// Relative tolerance between firmware and host values (exactly equal values, zeros included, always pass).
const REL_TOL: f64 = 1e-12;

const INSTALL_HINT: &str = "install the firmware toolchain with `rustup target add thumbv7em-none-eabihf` \
                            and `apt-get install -y qemu-system-arm` (CI does both)";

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

/// A firmware build and the QEMU machine it runs on.
struct Board {
    /// Its own target dir under `target/` (the outer `cargo test` holds the lock of the usual one).
    target_dir: &'static str,
    /// Extra cargo arguments (features, target-cpu).
    cargo: &'static [&'static str],
    qemu: &'static [&'static str],
}

/// The smoke run: Cortex-M4F (single-precision FPU) on `mps2-an386`.
const M4: Board = Board {
    target_dir: "firmware",
    cargo: &[],
    qemu: &["-cpu", "cortex-m4", "-machine", "mps2-an386"],
};

/// The whole controller: Cortex-M7 with its double-precision FPU (`target-cpu=cortex-m7`) on
/// `mps2-an500`, QEMU counting one instruction per nanosecond of virtual time (`-icount shift=0`).
const M7: Board = Board {
    target_dir: "firmware-m7",
    cargo: &[
        "--features",
        "controller",
        "--config",
        "target.thumbv7em-none-eabihf.rustflags=[\"-C\", \"target-cpu=cortex-m7\"]",
    ],
    qemu: &[
        "-cpu",
        "cortex-m7",
        "-machine",
        "mps2-an500",
        "-icount",
        "shift=0",
    ],
};

/// Builds the firmware for `board` and returns the ELF's path.
fn build_firmware(board: &Board) -> PathBuf {
    let root = workspace_root();
    let target_dir = root.join("target").join(board.target_dir);
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.args(["build", "--release", "-p", "tandem-firmware", "--target", TARGET])
        .args(board.cargo)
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

/// Runs the ELF under QEMU as `board` and returns its output, which must end in `# done` with exit status
/// 0. Kills QEMU after [`QEMU_TIMEOUT`].
fn run_qemu(elf: &Path, board: &Board) -> String {
    let mut child = Command::new(QEMU)
        .args(board.qemu)
        .arg("-nographic")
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
    let (stdout, stderr) = (
        out.join().expect("stdout reader"),
        err.join().expect("stderr reader"),
    );
    assert_eq!(
        status.code(),
        Some(0),
        "firmware under qemu exited with {status}\nstderr:\n{stderr}\nstdout tail:\n{}",
        stdout.lines().rev().take(10).collect::<Vec<_>>().join("\n")
    );
    assert!(
        stdout.lines().any(|l| l == "# done"),
        "firmware output lacks its `# done` line"
    );
    stdout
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
    let elf = build_firmware(&M4);
    let t_build = t0.elapsed();
    let t1 = Instant::now();
    let stdout = run_qemu(&elf, &M4);
    let t_run = t1.elapsed();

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

/// Section sizes of a 32-bit little-endian ELF by name (its section headers and their string table).
fn elf_sections(elf: &Path) -> Vec<(String, u64)> {
    let b = std::fs::read(elf).expect("read the firmware ELF");
    assert_eq!(&b[..5], b"\x7fELF\x01", "not a 32-bit ELF");
    let u16_at = |o: usize| u64::from(u16::from_le_bytes([b[o], b[o + 1]]));
    let u32_at = |o: usize| u64::from(u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]));
    let (shoff, shentsize, shnum, shstrndx) = (
        u32_at(0x20) as usize,
        u16_at(0x2e) as usize,
        u16_at(0x30) as usize,
        u16_at(0x32) as usize,
    );
    let header = |i: usize| shoff + i * shentsize;
    let strtab = u32_at(header(shstrndx) + 0x10) as usize;
    (0..shnum)
        .map(|i| {
            let h = header(i);
            let name_at = strtab + u32_at(h) as usize;
            let end = b[name_at..]
                .iter()
                .position(|&c| c == 0)
                .expect("a terminated name");
            let name = String::from_utf8_lossy(&b[name_at..name_at + end]).into_owned();
            (name, u32_at(h + 0x14))
        })
        .collect()
}

/// The whole controller on a Cortex-M7 (double-precision FPU) under QEMU: exp1's stand and first trot
/// steps, the NMPC and both robots' WBC steps per tick, every number of every tick bit-identical to the
/// same code on this host (the portable dense products: the same arithmetic everywhere), the firmware
/// within 512 KiB of flash and 1 MiB of RAM (statics and the painted stack's high-water mark), and its
/// instruction counts (QEMU's `-icount shift=0` virtual clock read through SysTick, calibrated by a loop
/// of known length) printed for the README's table.
#[test]
fn the_controller_on_a_cortex_m7_matches_the_host() {
    use tandem_firmware::controller::{options, write_tick, Controller, NoMeter, PASSES, TICKS};
    require_target();
    require_qemu();
    let elf = build_firmware(&M7);
    let stdout = run_qemu(&elf, &M7);

    let mut host_text = String::new();
    tandem_firmware::write_report(&mut host_text).expect("host report");
    let c = Controller::exp1().expect("exp1's controller");
    let mut wbc = Box::new([c.wbc().unwrap(), c.wbc().unwrap()]);
    let mut nmpc = Box::new(tandem_core::nmpc::Nmpc::new(options(PASSES[0].1)));
    for (pass, mode) in PASSES {
        let mut c = Controller::exp1().expect("exp1's controller");
        nmpc.options = options(mode);
        for tick in 0..TICKS {
            let r = c.tick(&mut nmpc, &mut wbc, &mut NoMeter).expect("a host tick");
            write_tick(&mut host_text, pass, tick, &r).unwrap();
        }
    }
    let host = parse_report(&host_text, "host report");
    let fw = parse_report(&stdout, "firmware output");
    let cmp = compare(&host, &fw);
    assert!(cmp.failures.is_empty(), "{}", cmp.failures.join("\n"));
    assert_eq!(cmp.bit_diff, 0, "not bit-identical: {}", cmp.worst);
    let statuses = |text: &str| -> Vec<String> {
        text.lines()
            .filter(|l| PASSES.iter().any(|(p, _)| l.starts_with(&format!("# {p} tick "))))
            .map(str::to_string)
            .collect()
    };
    assert_eq!(statuses(&stdout), statuses(&host_text));

    // The counter: 2 instructions per turn of the calibration loop, and a period of exactly 40.
    let calibration = stdout
        .lines()
        .find_map(|l| l.strip_prefix("# calibration: "))
        .expect("a calibration line");
    let (instructions, periods) = calibration
        .split_once(" instructions in ")
        .and_then(|(i, p)| {
            Some((
                i.parse::<u64>().ok()?,
                p.strip_suffix(" periods")?.parse::<u64>().ok()?,
            ))
        })
        .expect("`N instructions in P periods`");
    assert_eq!(instructions, 40 * periods, "{calibration}");
    let counts = |name: &str| -> Vec<(u64, u64)> {
        let prefix = format!("# periods {name} tick ");
        stdout
            .lines()
            .filter_map(|l| l.strip_prefix(prefix.as_str()))
            .map(|rest| {
                let (tick, p) = rest.split_once(": ").expect("`tick: periods`");
                (tick.parse().unwrap(), 40 * p.parse::<u64>().unwrap())
            })
            .collect()
    };
    let median = |mut v: Vec<u64>| {
        v.sort_unstable();
        v[v.len() / 2]
    };
    // Per pass: the solves' instructions, the tick 0 (cold) one apart, and per iteration.
    let mut figures = Vec::new();
    for (pass, _) in PASSES {
        let solves = counts(&format!("{pass} solve"));
        let steps = counts(&format!("{pass} wbc_step"));
        assert_eq!(solves.len() as u64, TICKS, "{pass}");
        assert_eq!(steps.len() as u64, 2 * TICKS, "{pass}");
        let iterations: Vec<u64> = host
            .iter()
            .filter(|(l, _)| l.starts_with(&format!("{pass}.")) && l.ends_with(".iterations"))
            .map(|(_, v)| *v as u64)
            .collect();
        let warm: Vec<u64> = solves[1..].iter().map(|s| s.1).collect();
        let per_iteration: Vec<u64> = solves[1..]
            .iter()
            .zip(&iterations[1..])
            .map(|(s, it)| s.1 / (*it).max(1))
            .collect();
        figures.push(format!(
            "{pass}: cold solve {} ({} iterations), warm solve median {} max {} ({}–{} iterations), per \
             iteration median {}, WBC step median {} max {}",
            solves[0].1,
            iterations[0],
            median(warm.clone()),
            warm.iter().max().unwrap(),
            iterations[1..].iter().min().unwrap(),
            iterations[1..].iter().max().unwrap(),
            median(per_iteration),
            median(steps.iter().map(|s| s.1).collect()),
            steps.iter().map(|s| s.1).max().unwrap(),
        ));
    }

    let sections = elf_sections(&elf);
    let size = |name: &str| {
        sections
            .iter()
            .filter(|(n, _)| n == name)
            .map(|(_, s)| s)
            .sum::<u64>()
    };
    let flash = size(".vector_table") + size(".text") + size(".rodata") + size(".data");
    let statics = size(".data") + size(".bss") + size(".uninit");
    let stack: u64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("# stack_high_water_bytes: "))
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .expect("a stack line");
    eprintln!(
        "cortex-m7 controller: flash {flash} B, static RAM {statics} B, stack high water {stack} B \
         (RAM {} B); instructions: {}",
        statics + stack,
        figures.join("; ")
    );
    assert!(flash <= 512 * 1024, "flash {flash} B > 512 KiB");
    assert!(
        statics + stack <= 1024 * 1024,
        "RAM {} B > 1 MiB",
        statics + stack
    );
}

/// The firmware's exp1 is the scenario file's: the same planner (model, trot, footholds, line, obstacles),
/// swing height and NMPC options (but the dense products, portable on the firmware) as `tandem-sim run`
/// builds from `host-sim/scenarios/exp1.toml`.
#[test]
fn the_firmware_runs_exp1_as_its_scenario_file_says() {
    use tandem_firmware::controller::{self, exp1};
    use tandem_mission::scenario::Scenario;
    use tandem_mission::setup::Setup;
    let scenario = Scenario::read(&tandem_testkit::shipped_scenario("exp1")).unwrap();
    let setup = Setup::new(&scenario).unwrap();
    let (file, firmware) = (setup.planner(), controller::planner().unwrap());
    assert_eq!(file.model, firmware.model);
    assert_eq!(file.gait, firmware.gait);
    assert_eq!(file.footholds, firmware.footholds);
    assert_eq!(file.line, firmware.line);
    assert_eq!(file.obstacles, firmware.obstacles);
    assert_eq!(scenario.gait.swing_height_m, exp1::SWING_HEIGHT);
    let (o, f) = (
        setup.options(),
        controller::options(tandem_core::nmpc::Mode::Converged),
    );
    assert_eq!(
        (o.max_iter, o.mode, o.tol, o.relax_penalty, o.relax_report),
        (f.max_iter, f.mode, f.tol, f.relax_penalty, f.relax_report)
    );
    assert_eq!(controller::TS, tandem_mission::setup::TS);
}

/// `tandem-sim run SCENARIO --simd portable ARGS` into `out`; its summary.json and its steps without
/// their wall-clock times.
fn sim_run(scenario: &str, out: &Path, args: &[&str]) -> (serde_json::Value, Vec<serde_json::Value>) {
    let path = tandem_testkit::shipped_scenario(scenario);
    let status = Command::new(tandem_sim_exe())
        .arg("run")
        .arg(&path)
        .args(["--simd", "portable", "--no-plots", "--quiet", "--out"])
        .arg(out)
        .args(args)
        .current_dir(workspace_root())
        .stdin(Stdio::null())
        .status()
        .expect("run tandem-sim");
    assert!(status.success(), "tandem-sim run {scenario} {args:?}: {status}");
    let read = |name: &str| std::fs::read_to_string(out.join(name)).expect(name);
    let summary: serde_json::Value = serde_json::from_str(&read("summary.json")).expect("summary.json");
    let steps = read("steps.jsonl")
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).expect("a step");
            v.as_object_mut().expect("a step object").remove("solve_ms");
            v
        })
        .collect();
    (summary, steps)
}

/// The summary without its wall-clock keys (and the link's record, which only a firmware run has).
fn deterministic(mut summary: serde_json::Value) -> serde_json::Value {
    let o = summary.as_object_mut().expect("a summary object");
    for key in ["solve_ms", "realtime_factor", "link"] {
        o.remove(key);
    }
    summary
}

/// The HIL firmware's ELF, built with the Cortex-M7 controller firmware.
fn hil_elf() -> PathBuf {
    let fw = build_firmware(&M7);
    let elf = fw.with_file_name("tandem-hil");
    assert!(elf.is_file(), "no HIL firmware at {}", elf.display());
    elf
}

/// exp1 and exp3 (its pushes included) run through the firmware as they run in this process: the same
/// summary in every key but the wall-clock ones and the same log tick by tick, bit for bit — the same
/// code on both sides, the portable dense products, IEEE `f64`, no FMA contraction, the same `libm`.
#[test]
fn exp1_and_exp3_through_the_firmware_equal_the_in_process_controller() {
    require_target();
    require_qemu();
    let elf = hil_elf();
    let dir = tempfile::tempdir().unwrap();
    let elf_arg = elf.to_str().expect("a UTF-8 path");
    let runs: Vec<_> = ["exp1", "exp3"]
        .map(|sc| {
            let (dir, elf) = (dir.path().to_path_buf(), elf_arg.to_string());
            std::thread::spawn(move || {
                let fw = sim_run(
                    sc,
                    &dir.join(format!("{sc}-fw")),
                    &["--controller", "firmware", "--firmware", &elf],
                );
                let host = sim_run(sc, &dir.join(format!("{sc}-host")), &[]);
                (sc, fw, host)
            })
        })
        .into_iter()
        .map(|h| h.join().expect("a run"))
        .collect();
    for (sc, (fw, fw_steps), (host, host_steps)) in runs {
        let link = &fw["link"];
        // steps.jsonl: a header line, then one line per tick.
        let ticks = fw_steps.iter().filter(|s| s.get("t").is_some()).count() as u64;
        assert_eq!(link["states_sent"], ticks, "{sc}: {link}");
        assert_eq!(link["plans_received"], ticks, "{sc}: {link}");
        assert_eq!(link["ticks_without_plan"], 0, "{sc}: {link}");
        assert_eq!(link["rejected_by_firmware"], 0, "{sc}: {link}");
        assert!(host.get("link").is_none(), "{sc}: the in-process run has no link");
        assert_eq!(fw["reached_goal"], true, "{sc}: {fw}");
        assert_eq!(deterministic(fw), deterministic(host), "{sc}");
        assert_eq!(fw_steps.len(), host_steps.len(), "{sc}");
        for (k, (a, b)) in fw_steps.iter().zip(&host_steps).enumerate() {
            assert_eq!(a, b, "{sc}: step {k} differs");
        }
    }
}

/// Frames lost or corrupted on the link, either way, are detected and counted — each corrupted frame by
/// the end that received it (the firmware's CRC and COBS checks, the host's) — and a tick without a plan
/// follows the last plan; a link that loses most frames ends the run (damping), it does not hang.
#[test]
fn link_faults_are_detected_counted_and_ridden_out() {
    require_target();
    require_qemu();
    let elf = hil_elf();
    let dir = tempfile::tempdir().unwrap();
    let fw = |fault: &str, duration: &str| {
        sim_run(
            "exp1",
            &dir.path().join(fault),
            &[
                "--controller",
                "firmware",
                "--firmware",
                elf.to_str().unwrap(),
                "--link-fault",
                fault,
                "--duration",
                duration,
            ],
        )
        .0
    };
    let n = |v: &serde_json::Value| v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"));

    let s = fw("corrupt:0.1", "3");
    let l = &s["link"];
    assert!(s["aborted"].is_null(), "{s}");
    let (to, from) = (n(&l["corrupted_to_firmware"]), n(&l["corrupted_from_firmware"]));
    assert!(to > 0 && from > 0, "{l}");
    // One bit flipped gives one refused frame, two where it made a zero (a COBS delimiter) inside it.
    assert!(
        n(&l["rejected_by_firmware"]) >= to && n(&l["rejected_by_firmware"]) <= 2 * to,
        "{l}"
    );
    let by_host: u64 = l["rejected_by_host"].as_object().unwrap().values().map(n).sum();
    assert!(by_host >= from && by_host <= 2 * from, "{l}");
    assert_eq!(n(&l["ticks_without_plan"]), to + from, "{l}");
    assert_eq!(n(&l["plans_received"]) + to + from, n(&l["states_sent"]), "{l}");
    assert_eq!(n(&s["status_counts"]["no_plan"]), to + from, "{s}");

    let s = fw("drop:0.1", "3");
    let l = &s["link"];
    assert!(s["aborted"].is_null(), "{s}");
    let lost = n(&l["dropped_to_firmware"]) + n(&l["dropped_from_firmware"]);
    assert!(lost > 0, "{l}");
    assert_eq!(n(&l["rejected_by_firmware"]), 0, "{l}");
    assert_eq!(n(&l["ticks_without_plan"]), lost, "{l}");
    assert!(n(&l["longest_without_plan"]) >= 1, "{l}");

    // Past the held plan's horizon (8 ticks without a plan) the run stops.
    let s = fw("drop:0.8", "25");
    let why = s["aborted"]
        .as_str()
        .unwrap_or_else(|| panic!("not stopped: {s}"));
    assert!(why.contains("no plan from the firmware for 8 ticks"), "{why}");
    assert_eq!(s["reached_goal"], false);
}

/// `--can-log` writes every frame of a HIL run as CAN-FD frames in candump's format; `tools/tandem_can.py
/// decode` — python-can's log readers and a decoder written from the link's specification, not from the
/// Rust one — reads back every message, field for field, as the Rust side recorded it, from the candump
/// log and from its conversions to ASC and BLF (python-can's `logconvert`); its encoder sends them onto a
/// bus (python-can's virtual one) and its monitor reassembles them unchanged.
#[test]
fn the_can_log_of_a_hil_run_decodes_in_python_as_recorded() {
    require_target();
    require_qemu();
    let python = common::venv_python();
    let elf = hil_elf();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("link.log");
    let log_arg = log.to_str().expect("a UTF-8 path");
    sim_run(
        "exp1",
        &dir.path().join("run"),
        &[
            "--controller",
            "firmware",
            "--firmware",
            elf.to_str().unwrap(),
            "--duration",
            "1",
            "--can-log",
            log_arg,
        ],
    );
    let lines = |p: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .lines()
            .map(|l| serde_json::from_str(l).expect("a JSON line"))
            .collect()
    };
    let recorded = lines(&log.with_extension("messages.jsonl"));
    // The hello each way, the setup, then 60 states and their plans.
    let kinds = |k: &str| recorded.iter().filter(|m| m["kind"] == k).count();
    assert_eq!(
        (kinds("hello"), kinds("setup"), kinds("state"), kinds("plan")),
        (2, 1, 60, 60)
    );
    let python_run = |args: &[&str]| {
        let out = Command::new(&python)
            .args(args)
            .current_dir(workspace_root())
            .output()
            .expect("run the venv's python");
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let mut logs = vec![log.clone()];
    for ext in ["asc", "blf"] {
        let converted = log.with_extension(ext);
        python_run(&["-m", "can.logconvert", log_arg, converted.to_str().unwrap()]);
        logs.push(converted);
    }
    for l in logs {
        let decoded = l.with_extension(format!(
            "{}.decoded.jsonl",
            l.extension().unwrap().to_str().unwrap()
        ));
        python_run(&[
            "tools/tandem_can.py",
            "decode",
            l.to_str().unwrap(),
            "--json",
            decoded.to_str().unwrap(),
        ]);
        let decoded = lines(&decoded);
        assert_eq!(decoded.len(), recorded.len(), "{}", l.display());
        for (k, (a, b)) in decoded.iter().zip(&recorded).enumerate() {
            assert_eq!(a, b, "{}: message {k}", l.display());
        }
    }
    // The tool's encoder and bus side: the recorded messages sent onto python-can's virtual bus and
    // monitored back.
    let back = dir.path().join("loopback.jsonl");
    let record = log.with_extension("messages.jsonl");
    python_run(&[
        "tools/tandem_can.py",
        "loopback",
        record.to_str().unwrap(),
        "--json",
        back.to_str().unwrap(),
    ]);
    assert_eq!(lines(&back), recorded);
}
