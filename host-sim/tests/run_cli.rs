//! The README's main job (`tandem-sim run host-sim/scenarios/exp1.toml`), `plot` from its log, and a small
//! `sweep`, through the command line as a user runs them.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn tandem_sim(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_tandem-sim"))
        .current_dir(root())
        .args(args)
        .output()
        .expect("run tandem-sim");
    assert!(
        out.status.success(),
        "tandem-sim {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

const PLOTS: [&str; 5] = ["layout", "velocity", "yaw", "forces", "barrier"];

/// The main job leaves a summary that says the team arrived safely, the log, the MCAP telemetry and every
/// plot; `plot` redraws the plots from the log alone.
#[test]
fn main_job_runs_exp1_and_leaves_plots_and_summary() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("exp1");
    let o = out_dir.to_str().unwrap();
    let stdout = tandem_sim(&["run", "host-sim/scenarios/exp1.toml", "--out", o, "--quiet"]).stdout;
    let text = String::from_utf8_lossy(&stdout);

    let s = read_json(&out_dir.join("summary.json"));
    assert_eq!(s["scenario"], "exp1");
    assert_eq!(s["reached_goal"], true);
    // The terminal gets a few lines for a person, drawn from the same summary; the JSON stays in the file.
    let distance = s["final_distance_to_goal_m"].as_f64().unwrap();
    assert!(
        text.contains(&format!(
            "exp1: reached the goal: payload {distance:.3} m from it"
        )),
        "{text}"
    );
    let held = s["held_at_s"].as_f64().unwrap();
    assert!(
        text.contains(&format!("held on all feet from t = {held:.2} s")),
        "{text}"
    );
    let min_h = s["min_h_m"].as_f64().unwrap();
    assert!(text.contains(&format!("min h {min_h:.4} m: ")), "{text}");
    assert!(text.contains(" vs obstacles["), "{text}");
    let median = s["solve_ms"]["median"].as_f64().unwrap();
    assert!(text.contains(&format!("solve {median:.2} ms median")), "{text}");
    assert!(
        text.contains(&format!("to {o} (the full summary in summary.json)")),
        "{text}"
    );
    assert!(!text.contains('{'), "no JSON on the terminal: {text}");
    assert!(s["min_h_m"].as_f64().unwrap() >= 0.0, "{s}");
    for key in [
        "final_distance_to_goal_m",
        "time_h_negative_s",
        "max_mount_error_m",
        "velocity_rmse_mps",
        "realtime_factor",
    ] {
        assert!(s[key].is_number(), "{key} missing in {s}");
    }
    for key in ["robot1", "robot2", "payload"] {
        assert!(s["min_h_per_body"][key].as_f64().unwrap() >= 0.0);
    }
    assert!(s["solve_ms"]["median"].as_f64().unwrap() > 0.0);
    assert!(s["iterations"]["max"].as_u64().unwrap() <= 10);
    let ticks: u64 = s["status_counts"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(ticks, 1500, "25 s at 60 Hz");

    let log = std::fs::read_to_string(out_dir.join("steps.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 1 + 1500, "a header and one line per tick");
    let check_plots = || {
        for name in PLOTS {
            let png = std::fs::read(out_dir.join(format!("{name}.png"))).unwrap();
            assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name}.png");
            let svg = std::fs::read_to_string(out_dir.join(format!("{name}.svg"))).unwrap();
            assert!(svg.contains("<svg"), "{name}.svg");
        }
    };
    check_plots();
    check_mcap(&out_dir.join("run.mcap"), 1500);
    for name in PLOTS {
        std::fs::remove_file(out_dir.join(format!("{name}.png"))).unwrap();
    }
    tandem_sim(&["plot", o]);
    check_plots();
}

/// The run's MCAP file, read by the official `mcap` Python reader (tools/mcap_check.py): the three topics,
/// one message per tick at its simulated time, the records decoding to what the summary says. CI has the
/// venv (`CI_REQUIRE_PIN=1`); elsewhere a missing venv skips this part with a note.
fn check_mcap(path: &Path, ticks: u64) {
    let Some(python) = tandem_testkit::venv_python("mcap") else {
        return;
    };
    let out = Command::new(&python)
        .arg(root().join("tools/mcap_check.py"))
        .arg(path)
        .output()
        .expect("run tools/mcap_check.py");
    assert!(
        out.status.success(),
        "mcap reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let topics: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(topics["/tandem/scenario"]["count"], 1);
    assert_eq!(topics["/tandem/scenario"]["first"]["scenario"], "exp1");
    let step = &topics["/tandem/step"];
    assert_eq!(step["count"].as_u64(), Some(ticks));
    assert_eq!(step["schema_encoding"], "jsonschema");
    assert_eq!(step["message_encoding"], "json");
    assert_eq!(step["first_time_ns"].as_u64(), Some(0));
    let last_t = step["last"]["t"].as_f64().unwrap();
    assert_eq!(step["last_time_ns"].as_u64(), Some((last_t * 1e9).round() as u64));
    assert_eq!(topics["/tandem/summary"]["first"]["reached_goal"], true);
}

#[test]
fn bad_scenarios_fail_with_a_message_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(
        &path,
        "name = \"bad\"\nduration_s = 20.0\nv_des = 0.3\nd_thr = 0.5\nstart = { payload_xy = [0.0, 0.0] }\n\
         goal = { payload_xy = [4.0, 0.0] }\n[plant]\npayload_mass = -1.0\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_tandem-sim"))
        .args(["run", path.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("plant.payload_mass") && !err.contains("panicked"),
        "{err}"
    );
}

/// The lockstep loop's runtime options are the full-order plant's: with the SRB plant they are refused by
/// name, not ignored.
#[test]
fn the_runtime_options_are_refused_on_the_srb_plant() {
    for flags in [&["--estimate"][..], &["--plan-delay-ms", "10"][..]] {
        let err = refused(flags);
        assert!(err.contains("need --plant mujoco"), "{err}");
    }
}

/// `tandem-sim run` of exp1 with `flags`, which must be refused as bad usage (exit 2) without a panic: its
/// standard error.
fn refused(flags: &[&str]) -> String {
    let mut args = vec!["run", "host-sim/scenarios/exp1.toml", "--quiet", "--no-plots"];
    args.extend_from_slice(flags);
    let out = Command::new(env!("CARGO_BIN_EXE_tandem-sim"))
        .current_dir(root())
        .args(&args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{flags:?}: {err}");
    assert!(!err.contains("panicked"), "{flags:?}: {err}");
    err
}

/// `--firmware-link` and the CAN bus's faults are checked before a run, each refusal naming its reason: an
/// unknown link, the link without `--controller firmware`, `--firmware` with a bus, a fault the UART does
/// not have, and a CAN interface this machine lacks (here: no CAN in the kernel at all).
#[test]
fn the_firmware_link_options_are_refused_with_their_reasons() {
    let any_file = root().join("Cargo.toml");
    let any_file = any_file.to_str().unwrap();
    let cases: [(&[&str], &[&str]); 5] = [
        (
            &["--controller", "firmware", "--firmware-link", "serial"],
            &["expected uart or can:IFACE"],
        ),
        (&["--firmware-link", "can:can0"], &["need --controller firmware"]),
        (
            &[
                "--controller",
                "firmware",
                "--firmware-link",
                "can:can0",
                "--firmware",
                any_file,
            ],
            &["a board on the bus runs its own"],
        ),
        (
            &[
                "--controller",
                "firmware",
                "--firmware",
                any_file,
                "--link-fault",
                "duplicate:0.1",
            ],
            &["a CAN bus's faults", "--firmware-link can:IFACE"],
        ),
        (
            &["--controller", "firmware", "--firmware-link", "can:tandemnone0"],
            &["no CAN support in this kernel", "no interface tandemnone0"],
        ),
    ];
    for (flags, reasons) in cases {
        let err = refused(flags);
        assert!(reasons.iter().any(|r| err.contains(r)), "{flags:?}: {err}");
    }
}

/// A small sweep, every case with the model fixed and with the payload estimated: one row per run in the
/// CSV, the rates and the heaviest payload per setting in sweep.json, the plots.
#[test]
fn sweep_writes_rates_and_the_heaviest_payload() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().to_str().unwrap();
    let stdout = tandem_sim(&[
        "sweep",
        "--masses",
        "5,11.2",
        "--pushes",
        "300",
        "--layouts",
        "1",
        "--estimate-payload",
        "both",
        "--out",
        o,
        "--quiet",
    ])
    .stdout;
    let text = String::from_utf8_lossy(&stdout);
    let csv = std::fs::read_to_string(dir.path().join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 8, "{csv}");
    let s = read_json(&dir.path().join("sweep.json"));
    assert_eq!(s["runs"], 8);
    assert_eq!(s["plant"], "srb");
    assert_eq!(s["fz_max_n"], 150.0);
    for (i, (estimate, how)) in [
        (false, "with the model fixed"),
        (true, "with the payload estimated"),
    ]
    .into_iter()
    .enumerate()
    {
        let setting = &s["settings"][i];
        assert_eq!(setting["estimate"], estimate, "{s}");
        // The paper's 11.2 kg goes through exp1's layout with the 5 kg model, and with it estimated.
        assert_eq!(setting["mass_success"][1][0].as_f64(), Some(11.2));
        assert_eq!(setting["mass_success"][1][1].as_f64(), Some(1.0), "{s}");
        assert_eq!(setting["heaviest_payload_kg"].as_f64(), Some(11.2), "{s}");
        assert!(
            text.contains(&format!(
                "heaviest payload carried through exp1's layout {how}: 11.2 kg"
            )),
            "{text}"
        );
        // A 300 N shove into the obstacles breaches a margin by far more than a push may: the sweep can
        // report failure.
        assert_eq!(setting["push_success"][0][1].as_f64(), Some(0.0), "{s}");
    }
    // kind, value, seed, estimate, …, final_mass_estimate_kg (column 13).
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let final_mass: Vec<f64> = rows
        .iter()
        .filter(|r| r[0] == "mass" && r[1] == "11.2" && r[3] == "true")
        .map(|r| r[13].parse().unwrap())
        .collect();
    assert_eq!(final_mass.len(), 1, "{csv}");
    assert!((final_mass[0] - 11.2).abs() < 0.5, "{csv}");
    for f in [
        "sweep_mass.png",
        "sweep_mass.svg",
        "sweep_push.png",
        "sweep_push.svg",
    ] {
        assert!(dir.path().join(f).exists(), "{f}");
    }
}
