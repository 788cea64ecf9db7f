//! Every shipped scenario loads, and every bounded key of a scenario ([`Scenario::bounds`]) refuses a value
//! just outside its range, naming the key and the range, and takes the bound itself.

use std::path::Path;
use tandem_mission::scenario::{number_paths, value_at, Scenario};

/// Every key a scenario has, the optional ones included.
const EVERY_KEY: &str = r#"
name = "every-key"
duration_s = 60.0
seed = 3
v_des = 0.3
d_thr = 0.5
measure_payload = false
robot = "go2"
start = { payload_xy = [0.0, 0.0], yaw = 0.0 }
goal = { payload_xy = [4.0, 0.0], tolerance_m = 0.05 }

[gait]
period_s = 0.4
stand_s = 0.5
raibert_gain = 0.03
reach_m = 0.12
swing_height_m = 0.08

[controller]
payload_mass = 5.0
payload_inertia = [0.05, 0.28, 0.3]
payload_mounts = [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]
robot_mount = [0.0, 0.0, 0.1]
max_iter = 10
mode = "rti"
rti_steps = 1
tol = 1e-8
mu = 0.6
fz_max = 150.0
lead_m = 0.25
margin_m = 0.01
estimate_payload = true
payload_mass_bounds = [1.0, 30.0]

[plant]
payload_mass = 11.2
payload_inertia = [0.1, 0.6, 0.7]
payload_mounts = [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]
robot_mount = [0.0, 0.0, 0.1]
dt = 1e-3
grf_lag_s = 0.01
grf_delay_s = 0.005

[plant.noise]
position_m = 0.001
angle_rad = 0.002
velocity_mps = 0.01
rate_radps = 0.02

[[obstacles]]
xy = [2.0, 1.0]
radius = 0.1

[[pushes]]
t0 = 6.0
t1 = 6.2
body = "robot2"
force = [0.0, 100.0, 0.0]
"#;

#[test]
fn every_shipped_scenario_loads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../host-sim/scenarios");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            Scenario::read(&path).unwrap_or_else(|e| panic!("{e:#}"));
            names.push(path.file_stem().unwrap().to_string_lossy().into_owned());
        }
    }
    names.sort();
    assert_eq!(names, ["exp1", "exp1_heavy", "exp2", "exp3", "exp4a", "exp4b"]);
}

/// Whether the key at `path` of `text` holds an integer.
fn integer(text: &str, path: &str) -> bool {
    value_at(&mut toml::from_str(text).unwrap(), path).is_some_and(|v| v.is_integer())
}

/// `text` with the value at `path` replaced by `v`, an integer if the key holds one.
fn with(text: &str, path: &str, v: f64) -> String {
    let mut doc: toml::Value = toml::from_str(text).unwrap();
    let value = value_at(&mut doc, path).unwrap_or_else(|| panic!("no `{path}`"));
    *value = if value.is_integer() {
        toml::Value::Integer(v as i64)
    } else {
        toml::Value::Float(v)
    };
    toml::to_string(&doc).unwrap()
}

/// A step off a bound, in its units: a millionth of it, at least a millionth.
fn step(bound: f64) -> f64 {
    1e-6 * bound.abs().max(1.0)
}

#[test]
fn every_bounded_key_refuses_a_value_just_outside_and_takes_its_bound() {
    let base = Scenario::parse(EVERY_KEY).unwrap();
    let rows = base.bounds();
    assert!(rows.len() > 60, "{} rows", rows.len());
    let (mut refused, mut taken) = (0, 0);
    for (key, _, range) in rows {
        let integer = integer(EVERY_KEY, &key);
        let unit = |b: f64| if integer { 1.0 } else { step(b) };
        for (bound, open, out) in [(range.lo, range.lo_open, -1.0), (range.hi, range.hi_open, 1.0)] {
            // Just outside: the bound itself if it is open, else a step beyond it (an unsigned key cannot
            // be written below zero).
            let outside = if open { bound } else { bound + out * unit(bound) };
            if !(integer && outside < 0.0) {
                let e = format!(
                    "{:#}",
                    Scenario::parse(&with(EVERY_KEY, &key, outside)).unwrap_err()
                );
                assert!(
                    e.contains(&format!("key `{key}`: ")) && e.contains(&range.to_string()),
                    "{key} = {outside}: {e}"
                );
                refused += 1;
            }
            // The bound itself (a step inside if it is open) is taken: the file parses, or what refuses it
            // is a check between keys (a course too long for the shortest `duration_s`).
            let inside = if open { bound - out * unit(bound) } else { bound };
            if let Err(e) = Scenario::parse(&with(EVERY_KEY, &key, inside)) {
                let e = format!("{e:#}");
                let range_error = e.starts_with(&format!("key `{key}`: ")) && e.contains(" is outside ");
                assert!(!range_error, "{key} = {inside}: {e}");
            } else {
                taken += 1;
            }
        }
    }
    println!("{refused} values refused, {taken} bounds taken");
    assert!(taken > 100, "{taken}");
}

/// The table of ranges covers every number of a scenario but its `seed` (any value is one), defaults
/// included.
#[test]
fn every_number_of_a_scenario_has_a_range() {
    let s = Scenario::parse(EVERY_KEY).unwrap();
    let paths = number_paths(&toml::Value::try_from(&s).unwrap());
    let rows = s.bounds();
    let keys: Vec<&str> = rows.iter().map(|r| r.0.as_str()).collect();
    for path in paths.iter().filter(|p| *p != "seed") {
        assert!(
            keys.contains(&path.as_str()),
            "`{path}` has no range in Scenario::bounds"
        );
    }
    assert_eq!(keys.len() + 1, paths.len(), "{keys:?}");
}

#[test]
fn errors_name_the_key_the_value_and_the_range() {
    let e = format!(
        "{:#}",
        Scenario::parse(&with(EVERY_KEY, "controller.max_iter", 1000.0)).unwrap_err()
    );
    assert!(
        e.starts_with("key `controller.max_iter`: 1000 is outside [1, 100] ("),
        "{e}"
    );
    for (key, v) in [
        ("duration_s", 1e300),
        ("duration_s", -1.0),
        ("plant.grf_delay_s", 1e300),
        ("pushes[0].t1", 1e300),
    ] {
        let e = format!("{:#}", Scenario::parse(&with(EVERY_KEY, key, v)).unwrap_err());
        assert!(e.contains(&format!("key `{key}`")) && e.len() < 300, "{e}");
    }
    let e = format!(
        "{:#}",
        Scenario::parse(&EVERY_KEY.replace("grf_lag_s = 0.01", "grf_lag_s = nan")).unwrap_err()
    );
    assert!(e.contains("key `plant.grf_lag_s`: NaN is outside [0, 1]"), "{e}");
}

/// What fuzzing found (`fuzz/corpus/toml_scenario/crash-*`): an array longer than its key holds is
/// refused, not cut to length; a syntax error gives a reason and its place.
#[test]
fn longer_arrays_and_syntax_errors_are_refused_with_a_reason() {
    let e = format!(
        "{:#}",
        Scenario::parse(&EVERY_KEY.replace("xy = [2.0, 1.0]", "xy = [2.0, 1.0, 7.0]")).unwrap_err()
    );
    assert_eq!(
        e,
        "key `obstacles[0].xy`: invalid length 3, expected an array of length 2"
    );
    let e = format!("{:#}", Scenario::parse("name = ").unwrap_err());
    assert_eq!(e, "line 1, column 8: not valid TOML");
    let e = format!(
        "{:#}",
        Scenario::parse("name = \"a\"\nname = \"b\"\n").unwrap_err()
    );
    assert_eq!(e, "line 2, column 1: duplicate key `name` in document root");
}

/// The payload estimator's keys: a model mass outside the estimate's bounds, bounds out of order and a
/// misspelt key are refused, each naming its key.
#[test]
fn payload_estimation_keys_are_refused_by_name() {
    for (edit, key) in [
        ("payload_mass = 5.0", "payload_mass = 40.0"),
        (
            "payload_mass_bounds = [1.0, 30.0]",
            "payload_mass_bounds = [10.0, 2.0]",
        ),
        ("estimate_payload = true", "estimate_payloads = true"),
    ]
    .map(|(from, to)| (EVERY_KEY.replacen(from, to, 1), to))
    {
        let e = format!("{:#}", Scenario::parse(&edit).unwrap_err());
        let named = match key.split(' ').next().unwrap() {
            "payload_mass" => {
                "key `controller.payload_mass`: 40 kg is not within `controller.payload_mass_bounds`"
            }
            "payload_mass_bounds" => "key `controller.payload_mass_bounds[1]`: 2 is outside [10, 50]",
            _ => "estimate_payloads",
        };
        assert!(e.contains(named), "{key}: {e}");
    }
    let mut off = EVERY_KEY.replacen("estimate_payload = true", "estimate_payload = false", 1);
    off = off.replacen("payload_mass = 5.0", "payload_mass = 40.0", 1);
    Scenario::parse(&off).expect("without estimation the bounds do not bind the model's mass");
}

/// `controller.fz_max` takes a force in N or `"motors"`, which the NMPC's model resolves to what the
/// robot's motors push at its home pose; any other word, or a force out of range, is refused by key.
#[test]
fn the_normal_force_bound_is_newtons_or_the_motors() {
    let motors = Scenario::parse(&EVERY_KEY.replacen("fz_max = 150.0", "fz_max = \"motors\"", 1)).unwrap();
    let setup = tandem_mission::setup::Setup::new(&motors).unwrap();
    let capacity = setup.desc.home_normal_force_capacity();
    assert_eq!(setup.model.friction.fz_max, capacity);
    assert!(capacity > 150.0, "{capacity}");
    let newtons = Scenario::parse(&EVERY_KEY.replacen("fz_max = 150.0", "fz_max = 200", 1)).unwrap();
    assert_eq!(
        tandem_mission::setup::Setup::new(&newtons)
            .unwrap()
            .model
            .friction
            .fz_max,
        200.0
    );
    for (to, named) in [
        ("fz_max = \"lots\"", "key `controller.fz_max`"),
        (
            "fz_max = -5.0",
            "key `controller.fz_max`: -5 is outside (0, 1000]",
        ),
    ] {
        let e = format!(
            "{:#}",
            Scenario::parse(&EVERY_KEY.replacen("fz_max = 150.0", to, 1)).unwrap_err()
        );
        assert!(e.contains(named), "{to}: {e}");
    }
}
