//! `tandem-sim eval` on the shipped instance and its IPOPT reference solution, and on broken files.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn tandem_sim(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_tandem-sim"))
        .args(args)
        .output()
        .expect("run tandem-sim")
}

/// `tandem-sim eval INSTANCE --solution SOLUTION`.
fn eval(instance: &Path, solution: &Path) -> std::process::Output {
    tandem_sim(&[
        "eval",
        instance.to_str().unwrap(),
        "--solution",
        solution.to_str().unwrap(),
    ])
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn standstill_reference_solution_scores_as_ipopt_reported() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("eval.json");
    let inst = data("standstill.json");
    let sol = data("standstill.result.json");
    let run = tandem_sim(&[
        "eval",
        inst.to_str().unwrap(),
        "--solution",
        sol.to_str().unwrap(),
        "--json",
        out.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let report = read_json(&out);
    let reference = read_json(&sol);
    let (cost, ipopt_cost) = (
        report["cost"].as_f64().unwrap(),
        reference["cost"].as_f64().unwrap(),
    );
    assert!(
        (cost - ipopt_cost).abs() <= 1e-9 * ipopt_cost.abs(),
        "cost {cost} vs IPOPT {ipopt_cost}"
    );
    let parts: f64 = ["stage_state", "terminal", "grf", "lambda"]
        .iter()
        .map(|k| report["cost_breakdown"][k].as_f64().unwrap())
        .sum();
    assert!(
        (parts - cost).abs() <= 1e-12 * cost,
        "breakdown sums to {parts}, cost {cost}"
    );
    for family in ["dynamics", "coupling", "friction", "barrier", "initial_state"] {
        let v = report["violations"][family].as_f64().unwrap();
        assert!((0.0..=1e-7).contains(&v), "{family} violation {v}");
    }
    assert!(report["max_violation"].as_f64().unwrap() <= 1e-7);
    let text = String::from_utf8_lossy(&run.stdout);
    assert!(text.contains("cost") && text.contains("barrier"), "{text}");
}

/// A perturbed candidate is scored as violating exactly the family that was disturbed.
#[test]
fn a_disturbed_candidate_shows_its_violation() {
    let dir = tempfile::tempdir().unwrap();
    let mut sol = read_json(&data("standstill.result.json"));
    // Robot 1's final x-position moved by 1 cm: only the last transition breaks, by exactly 1 cm.
    let p = sol["x"][8][0].as_f64().unwrap();
    sol["x"][8][0] = Value::from(p + 0.01);
    let cand = dir.path().join("cand.json");
    std::fs::write(&cand, sol.to_string()).unwrap();
    let out = dir.path().join("eval.json");
    let inst = data("standstill.json");
    let run = tandem_sim(&[
        "eval",
        inst.to_str().unwrap(),
        "--solution",
        cand.to_str().unwrap(),
        "--json",
        out.to_str().unwrap(),
    ]);
    assert!(run.status.success());
    let report = read_json(&out);
    let dynamics = report["violations"]["dynamics"].as_f64().unwrap();
    assert!((dynamics - 0.01).abs() < 1e-9, "dynamics violation {dynamics}");
    assert!(report["violations"]["initial_state"].as_f64().unwrap() <= 1e-12);
    assert!(report["violations"]["coupling"].as_f64().unwrap() <= 1e-7);
}

/// An edit that breaks an instance.
type Mutation = Box<dyn FnOnce(&mut Value)>;

/// Writes a broken copy of the instance and returns `eval`'s stderr, requiring a non-zero exit.
fn eval_error(mutate: impl FnOnce(&mut Value)) -> String {
    let dir = tempfile::tempdir().unwrap();
    let mut inst = read_json(&data("standstill.json"));
    mutate(&mut inst);
    let path = dir.path().join("bad.json");
    std::fs::write(&path, inst.to_string()).unwrap();
    let sol = data("standstill.result.json");
    let run = eval(&path, &sol);
    assert!(!run.status.success(), "a broken instance was accepted");
    String::from_utf8_lossy(&run.stderr).into_owned()
}

#[test]
fn bad_instances_are_refused_naming_the_field() {
    let cases: Vec<(Mutation, &str)> = vec![
        (
            Box::new(|v| {
                v["model"]["payload"].as_object_mut().unwrap().remove("mass");
            }),
            "model.payload",
        ),
        (
            Box::new(|v| {
                v["x0"].as_array_mut().unwrap().pop();
            }),
            "x0",
        ),
        (
            Box::new(|v| {
                v["xref"].as_array_mut().unwrap().pop();
            }),
            "xref",
        ),
        (
            Box::new(|v| {
                v["xref"][4].as_array_mut().unwrap().push(Value::from(1.0));
            }),
            "xref[4]",
        ),
        (
            Box::new(|v| {
                v["contacts"][2][1].as_array_mut().unwrap().pop();
            }),
            "contacts[2][1]",
        ),
        (
            Box::new(|v| {
                v["contacts"].as_array_mut().unwrap().pop();
            }),
            "contacts",
        ),
        (
            Box::new(|v| v["contacts"][0][0][0] = Value::from(1.0)),
            "contacts[0][0][0]",
        ),
        (
            Box::new(|v| {
                v["feet"][5][0].as_array_mut().unwrap().pop();
            }),
            "feet[5][0]",
        ),
        (
            Box::new(|v| v["model"]["robot"]["mass"] = Value::from(-15.0)),
            "model.robot.mass",
        ),
        (
            Box::new(|v| v["model"]["horizon"] = Value::from(10)),
            "model.horizon",
        ),
        (
            Box::new(|v| v["model"]["cbf"]["alpha1"] = Value::from(1.5)),
            "model.cbf.alpha1",
        ),
        (Box::new(|v| v["x0"][3] = Value::from("NaN")), "x0[3]"),
    ];
    for (mutate, field) in cases {
        let err = eval_error(mutate);
        assert!(err.contains(field), "error does not name `{field}`: {err}");
    }
}

/// JSON cannot spell NaN; Python's `json` writes a bare `NaN` token, which must be refused clearly.
#[test]
fn bare_nan_tokens_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(data("standstill.json")).unwrap();
    // The first "0.28" in the file is the robot's third inertia entry.
    let broken = text.replacen("0.28", "NaN", 1);
    let path = dir.path().join("nan.json");
    std::fs::write(&path, broken).unwrap();
    let sol = data("standstill.result.json");
    let run = eval(&path, &sol);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("model.robot.inertia_body[2]") && err.contains("nan.json"),
        "{err}"
    );
}

#[test]
fn bad_solutions_are_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let mut sol = read_json(&data("standstill.result.json"));
    sol["u"][2].as_array_mut().unwrap().truncate(30);
    let path = dir.path().join("sol.json");
    std::fs::write(&path, sol.to_string()).unwrap();
    let inst = data("standstill.json");
    let run = eval(&inst, &path);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("u[2]") && err.contains("34"), "{err}");
    let missing = tandem_sim(&[
        "eval",
        inst.to_str().unwrap(),
        "--solution",
        "/nonexistent/file.json",
    ]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/file.json"));
}
