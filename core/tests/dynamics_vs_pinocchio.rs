//! The full-order dynamics of the Go2 (`tandem_core::dynamics`) against Pinocchio loading the MJCF the
//! description came from: foot positions, foot Jacobians, their drift `J̇ v`, the mass matrix and the bias
//! forces at 200 random states, each to 1e-9 relative (`‖ours − pinocchio‖∞ ≤ 1e-9 · max(1,
//! ‖pinocchio‖∞)` per quantity per state).
//!
//! The reference data (`tests/data/go2_dynamics_reference.json`) is written by
//! `tools/pinocchio_reference.py`; a second test reruns that script and checks that it reproduces the file.
//! The conventions (state layout, joint order, foot point, armature) are those of
//! `core/src/dynamics/mod.rs`; the script maps Pinocchio's to them.

use std::path::{Path, PathBuf};
use std::process::Command;
use tandem_core::dynamics::{Model, NQ, NV};
use tandem_core::math::max_or_nan;
use tandem_core::robot::{RobotDescription, LEGS};

/// Relative tolerance against Pinocchio.
const TOLERANCE: f64 = 1e-9;
/// Relative tolerance between the checked-in reference and a fresh run of the script.
const REPRODUCIBLE: f64 = 1e-12;
/// The quantities of a reference case, in the file's key order after `q` and `v`.
const QUANTITIES: [&str; 5] = ["feet", "jacobians", "drifts", "mass_matrix_upper", "bias"];

// ---------------------------------------------------------------------------------------------------------
// A minimal JSON reader (the core has no JSON dependency; this file needs only numbers, strings, arrays and
// objects, and reads floats back exactly through `str::parse::<f64>`).
// ---------------------------------------------------------------------------------------------------------

#[derive(Debug, PartialEq)]
enum Json {
    Null,
    Bool(bool),
    Num(f64),
    Str(String),
    Arr(Vec<Json>),
    Obj(Vec<(String, Json)>),
}

impl Json {
    fn parse(text: &str) -> Json {
        let mut p = Parser {
            s: text.as_bytes(),
            i: 0,
        };
        let v = p.value();
        p.ws();
        assert_eq!(p.i, p.s.len(), "trailing characters after the JSON value");
        v
    }

    fn get(&self, key: &str) -> &Json {
        match self {
            Json::Obj(fields) => {
                &fields
                    .iter()
                    .find(|(k, _)| k == key)
                    .unwrap_or_else(|| panic!("no key {key}"))
                    .1
            }
            _ => panic!("not an object (looking for {key})"),
        }
    }

    fn arr(&self) -> &[Json] {
        match self {
            Json::Arr(a) => a,
            other => panic!("not an array: {other:?}"),
        }
    }

    fn num(&self) -> f64 {
        match self {
            Json::Num(v) => *v,
            other => panic!("not a number: {other:?}"),
        }
    }

    fn str(&self) -> &str {
        match self {
            Json::Str(s) => s,
            other => panic!("not a string: {other:?}"),
        }
    }

    /// Every number of a (nested) array, depth first.
    fn flat(&self) -> Vec<f64> {
        fn walk(j: &Json, out: &mut Vec<f64>) {
            match j {
                Json::Arr(a) => a.iter().for_each(|x| walk(x, out)),
                other => out.push(other.num()),
            }
        }
        let mut out = Vec::new();
        walk(self, &mut out);
        out
    }

    fn array<const N: usize>(&self) -> [f64; N] {
        self.flat()
            .try_into()
            .unwrap_or_else(|v: Vec<f64>| panic!("{} numbers, expected {N}", v.len()))
    }
}

struct Parser<'a> {
    s: &'a [u8],
    i: usize,
}

impl Parser<'_> {
    fn ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
            self.i += 1;
        }
    }

    fn eat(&mut self, c: u8) {
        self.ws();
        assert_eq!(
            self.s.get(self.i),
            Some(&c),
            "expected '{}' at byte {}",
            c as char,
            self.i
        );
        self.i += 1;
    }

    fn value(&mut self) -> Json {
        self.ws();
        match self.s.get(self.i) {
            Some(b'{') => {
                self.i += 1;
                let mut fields = Vec::new();
                self.ws();
                if self.s.get(self.i) == Some(&b'}') {
                    self.i += 1;
                    return Json::Obj(fields);
                }
                loop {
                    self.ws();
                    let key = self.string();
                    self.eat(b':');
                    fields.push((key, self.value()));
                    self.ws();
                    self.i += 1;
                    match self.s[self.i - 1] {
                        b',' => continue,
                        b'}' => return Json::Obj(fields),
                        c => panic!("unexpected '{}' in an object at byte {}", c as char, self.i - 1),
                    }
                }
            }
            Some(b'[') => {
                self.i += 1;
                let mut items = Vec::new();
                self.ws();
                if self.s.get(self.i) == Some(&b']') {
                    self.i += 1;
                    return Json::Arr(items);
                }
                loop {
                    items.push(self.value());
                    self.ws();
                    self.i += 1;
                    match self.s[self.i - 1] {
                        b',' => continue,
                        b']' => return Json::Arr(items),
                        c => panic!("unexpected '{}' in an array at byte {}", c as char, self.i - 1),
                    }
                }
            }
            Some(b'"') => Json::Str(self.string()),
            Some(b't') => self.word("true", Json::Bool(true)),
            Some(b'f') => self.word("false", Json::Bool(false)),
            Some(b'n') => self.word("null", Json::Null),
            _ => {
                let start = self.i;
                while self.i < self.s.len()
                    && matches!(self.s[self.i], b'-' | b'+' | b'.' | b'e' | b'E' | b'0'..=b'9')
                {
                    self.i += 1;
                }
                let text = std::str::from_utf8(&self.s[start..self.i]).unwrap();
                Json::Num(
                    text.parse()
                        .unwrap_or_else(|_| panic!("bad number {text:?} at byte {start}")),
                )
            }
        }
    }

    fn word(&mut self, w: &str, v: Json) -> Json {
        assert!(
            self.s[self.i..].starts_with(w.as_bytes()),
            "bad literal at byte {}",
            self.i
        );
        self.i += w.len();
        v
    }

    fn string(&mut self) -> String {
        self.eat(b'"');
        let mut out = String::new();
        loop {
            let c = self.s[self.i];
            self.i += 1;
            match c {
                b'"' => return out,
                b'\\' => {
                    let e = self.s[self.i];
                    self.i += 1;
                    match e {
                        b'"' | b'\\' | b'/' => out.push(e as char),
                        b'n' => out.push('\n'),
                        b't' => out.push('\t'),
                        b'u' => {
                            let hex = std::str::from_utf8(&self.s[self.i..self.i + 4]).unwrap();
                            out.push(char::from_u32(u32::from_str_radix(hex, 16).unwrap()).unwrap());
                            self.i += 4;
                        }
                        _ => panic!("unsupported escape \\{}", e as char),
                    }
                }
                // Python's json.dumps escapes everything outside ASCII.
                _ if c.is_ascii() => out.push(c as char),
                _ => panic!("non-ASCII byte in a string at byte {}", self.i - 1),
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------------------
// Comparison
// ---------------------------------------------------------------------------------------------------------

/// `‖x‖∞`, NaN if any entry is NaN (so a NaN residual fails the tolerance instead of scoring zero).
fn inf_norm(x: impl IntoIterator<Item = f64>) -> f64 {
    x.into_iter().fold(0.0, |m, v| max_or_nan(m, v.abs()))
}

/// The worst case of one quantity: absolute error `‖a − b‖∞` and the relative measure
/// `‖a − b‖∞ / max(1, ‖b‖∞)` that is held to the tolerance, with the case index.
#[derive(Clone, Copy, Debug, Default)]
struct Worst {
    absolute: f64,
    relative: f64,
    case: usize,
}

impl Worst {
    fn record(&mut self, case: usize, a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len(), "case {case}: lengths differ");
        let absolute = inf_norm(a.iter().zip(b).map(|(x, y)| x - y));
        let relative = absolute / max_or_nan(inf_norm(b.iter().copied()), 1.0);
        // NaN never compares greater: record it so that the check below fails.
        if relative.is_nan() || relative > self.relative {
            *self = Worst {
                absolute,
                relative,
                case,
            };
        }
    }
}

/// Prints the table, then fails if any quantity's worst relative error is above `tol` (or NaN).
fn report(title: &str, names: &[&str], worst: &[Worst], tol: f64) {
    println!("{title}: worst error per quantity (relative = ‖a − b‖∞ / max(1, ‖b‖∞), tolerance {tol:e})");
    for (name, w) in names.iter().zip(worst) {
        println!(
            "  {name:<18} absolute {:9.3e}  relative {:9.3e}  (case {})",
            w.absolute, w.relative, w.case
        );
    }
    for (name, w) in names.iter().zip(worst) {
        assert!(
            w.relative <= tol,
            "{title}: {name} off by {:e} relative in case {}",
            w.relative,
            w.case
        );
    }
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn reference_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/go2_dynamics_reference.json")
}

fn load(path: &Path) -> Json {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Json::parse(&text)
}

/// Our values of [`QUANTITIES`] at one reference case, flattened the way the file stores them.
fn ours(model: &Model, q: &[f64; NQ], v: &[f64; NV]) -> [Vec<f64>; 5] {
    let kin = model.kinematics(q).expect("reference configuration is valid");
    let feet = LEGS
        .iter()
        .flat_map(|&leg| <[f64; 3]>::from(kin.foot(leg)))
        .collect();
    let jacobians = LEGS
        .iter()
        .flat_map(|&leg| kin.foot_jacobian(leg).into_iter().flatten())
        .collect();
    let drifts = model
        .foot_drifts(&kin, v)
        .expect("finite velocity")
        .into_iter()
        .flat_map(<[f64; 3]>::from)
        .collect();
    let m = model.mass_matrix(&kin);
    let upper = (0..NV).flat_map(|r| m[r][r..].to_vec()).collect();
    let bias = model.bias_forces(&kin, v).expect("finite velocity").to_vec();
    [feet, jacobians, drifts, upper, bias]
}

#[test]
fn dynamics_match_pinocchio() {
    let reference = load(&reference_path());
    let robot = RobotDescription::go2();
    let model = Model::new(&robot, reference.get("gravity").num()).expect("physical description");

    // The conventions the file was written in: masses, and armature on the joints (mapped to motor order).
    let total = reference.get("total_mass").num();
    assert!(
        (total - robot.total_mass()).abs() <= 1e-12 * total,
        "total mass {total}"
    );
    let armature = reference.get("armature").array::<NV>();
    for leg in LEGS {
        for (j, spec) in robot.leg(leg).joints.iter().enumerate() {
            assert_eq!(
                armature[6 + leg.motor_index(j)],
                spec.armature,
                "{} joint {j}",
                leg.name()
            );
        }
    }
    assert_eq!(armature[..6], [0.0; 6]);

    let cases = reference.get("cases").arr();
    assert!(cases.len() >= 200, "{} cases", cases.len());
    let mut worst = [Worst::default(); 5];
    for (i, case) in cases.iter().enumerate() {
        let q = case.get("q").array::<NQ>();
        let v = case.get("v").array::<NV>();
        for (w, (name, value)) in worst.iter_mut().zip(QUANTITIES.iter().zip(ours(&model, &q, &v))) {
            w.record(i, &value, &case.get(name).flat());
        }
    }
    println!(
        "{} cases, Pinocchio {}, {}",
        cases.len(),
        reference.get("pinocchio").str(),
        reference.get("mjcf").str()
    );
    report("tandem vs Pinocchio", &QUANTITIES, &worst, TOLERANCE);
}

/// Reruns `tools/pinocchio_reference.py` and compares its output with the checked-in file: the data can be
/// regenerated, and it is what the script computes now. Needs the repo's venv with Pinocchio
/// (`bash tools/setup-venv.sh`); without it the test is skipped with a note, unless `CI_REQUIRE_PIN=1`, which
/// makes a missing venv a failure.
#[test]
fn reference_script_reproduces_the_data() {
    let Some(python) = tandem_testkit::venv_python("pinocchio") else {
        return;
    };
    let out = std::env::temp_dir().join(format!("tandem-pinocchio-reference-{}.json", std::process::id()));
    let run = Command::new(&python)
        .arg(repo().join("tools/pinocchio_reference.py"))
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run the reference script");
    assert!(
        run.status.success(),
        "tools/pinocchio_reference.py failed:\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let fresh = load(&out);
    std::fs::remove_file(&out).ok();
    let checked_in = load(&reference_path());

    for key in ["mjcf_sha256", "mjcf", "conventions"] {
        assert_eq!(fresh.get(key).str(), checked_in.get(key).str(), "{key}");
    }
    for key in ["seed", "gravity", "total_mass"] {
        assert_eq!(fresh.get(key).num(), checked_in.get(key).num(), "{key}");
    }
    assert_eq!(fresh.get("armature").flat(), checked_in.get("armature").flat());
    let (a, b) = (fresh.get("cases").arr(), checked_in.get("cases").arr());
    assert_eq!(a.len(), b.len(), "number of cases");
    let names: Vec<&str> = ["q", "v"].iter().chain(QUANTITIES.iter()).copied().collect();
    let mut worst = vec![Worst::default(); names.len()];
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        for (w, name) in worst.iter_mut().zip(&names) {
            w.record(i, &x.get(name).flat(), &y.get(name).flat());
        }
    }
    println!(
        "fresh run with Pinocchio {} against the file's Pinocchio {}",
        fresh.get("pinocchio").str(),
        checked_in.get("pinocchio").str()
    );
    report("rerun vs checked-in", &names, &worst, REPRODUCIBLE);
}

/// A NaN in our values or in the reference fails the comparison: its error is NaN, which no tolerance
/// passes (the ∞-norm's `f64::max` fold used to drop it and score the case as exact).
#[test]
fn a_nan_value_fails_the_comparison() {
    let cases = [
        ([1.0, f64::NAN, 3.0], [1.0, 2.0, 3.0]),
        ([1.0, 2.0, 3.0], [1.0, 2.0, f64::NAN]),
    ];
    for (ours, reference) in cases {
        let mut w = Worst::default();
        w.record(0, &[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]);
        w.record(1, &ours, &reference);
        assert!(w.absolute.is_nan() && w.relative.is_nan() && w.case == 1, "{w:?}");
        let failed = std::panic::catch_unwind(move || report("NaN", &["x"], &[w], TOLERANCE)).is_err();
        assert!(failed, "a NaN passed the tolerance");
    }
}

/// The reader reads what the script writes, floats exactly.
#[test]
fn json_reader_round_trips_floats() {
    let j = Json::parse(
        r#"{"a": [0.1, -2.5e-17, 1e300, 0.30000000000000004], "s": "x\"\u00e9", "t": [true, null, []]}"#,
    );
    assert_eq!(j.get("a").flat(), vec![0.1, -2.5e-17, 1e300, 0.30000000000000004]);
    assert_eq!(j.get("s").str(), "x\"é");
    assert_eq!(
        j.get("t"),
        &Json::Arr(vec![Json::Bool(true), Json::Null, Json::Arr(vec![])])
    );
}
