//! The JSON files of FORMULATION.md: instance files (`parse_json::<InstanceFile>` then
//! `InstanceFile::to_problem`, what `load_problem` does with a file's text) and result files
//! (`parse_json::<ResultFile>` then `ResultFile::to_trajectory`). The input is the file's text (invalid
//! UTF-8 replaced, as `String::from_utf8_lossy` does).
//!
//! A refusal names its field (``field `F`: reason`` from the parser and the shape checks, `` `F` reason``
//! from the core's validation) and gives a reason; a file that parses serializes to one that parses to
//! the same value; an accepted problem or trajectory passes the core's validation and holds the file's
//! numbers where the file put them.

use std::fmt::Debug;

use serde::de::DeserializeOwned;
use serde::Serialize;
use tandem_core::model::team::Integrator;
use tandem_mission::instance::{parse_json, InstanceFile, IntegratorFile};
use tandem_mission::solution::ResultFile;

pub fn json_instance(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let Some(file) = parsed::<InstanceFile>(&text) else {
        return;
    };
    let p = match file.to_problem() {
        Ok(p) => p,
        Err(e) => return refusal(&format!("{e:#}")),
    };
    p.validate()
        .unwrap_or_else(|e| panic!("an accepted problem fails validation: {e}"));
    let m = &file.model;
    let t = &p.model.team;
    assert_eq!(
        [t.ts, t.gravity, t.robot.mass, t.payload.mass],
        [m.ts, m.gravity, m.robot.mass, m.payload.mass]
    );
    assert_eq!([p.model.friction.mu, p.model.friction.fz_max], [m.mu, m.fz_max]);
    assert_eq!(p.model.weights.q, m.weights.q);
    assert_eq!(p.model.cbf.d_thr, m.cbf.d_thr);
    let integrator = match m.integrator {
        IntegratorFile::Euler => Integrator::Euler,
        IntegratorFile::Rk4 => Integrator::Rk4,
    };
    assert_eq!(t.integrator, integrator);
    assert_eq!(p.x0[..], file.x0[..]);
    assert!(p.xref.iter().map(|r| &r[..]).eq(file.xref.iter().map(|r| &r[..])));
    for (k, stage) in p.stages.iter().enumerate() {
        for (i, robot) in stage.contact.iter().enumerate() {
            assert_eq!(robot[..], file.contacts[k][i][..]);
            for (leg, foot) in stage.feet[i].iter().enumerate() {
                assert_eq!([foot.x, foot.y, foot.z][..], file.feet[k][i][leg][..]);
            }
        }
    }
    assert_eq!(p.obstacles[..], file.obstacles[..]);
}

pub fn json_result(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let Some(file) = parsed::<ResultFile>(&text) else {
        return;
    };
    let traj = match file.to_trajectory() {
        Ok(traj) => traj,
        Err(e) => return refusal(&format!("{e:#}")),
    };
    traj.validate()
        .unwrap_or_else(|e| panic!("an accepted trajectory fails validation: {e}"));
    assert!(traj.x.iter().map(|r| &r[..]).eq(file.x.iter().map(|r| &r[..])));
    assert!(traj.u.iter().map(|r| &r[..]).eq(file.u.iter().map(|r| &r[..])));
    // A result file of the trajectory alone gives the same trajectory.
    let alone = ResultFile::from_trajectory(&traj);
    assert_eq!(alone.to_trajectory().unwrap(), traj);
}

/// `text` parsed, or `None` after checking the refusal; what parses serializes to a text that parses to
/// the same value, and serializes to the same text again.
fn parsed<T: Serialize + DeserializeOwned + Debug>(text: &str) -> Option<T> {
    let value = match parse_json::<T>(text) {
        Ok(value) => value,
        Err(e) => {
            refusal(&format!("{e:#}"));
            return None;
        }
    };
    let once = serde_json::to_string(&value).expect("a parsed file serializes");
    let again: T =
        parse_json(&once).unwrap_or_else(|e| panic!("its serialization is refused: {e:#}\n{once}"));
    assert_eq!(
        format!("{again:?}"),
        format!("{value:?}"),
        "serialized and parsed again, the value changed:\n{once}"
    );
    assert_eq!(serde_json::to_string(&again).unwrap(), once);
    Some(value)
}

/// A refusal names a field, ``field `F`: reason`` or `` `F` reason``, and gives a reason.
fn refusal(message: &str) {
    let rest = message.strip_prefix("field ").unwrap_or(message);
    // (A field may be named `` (a key "" the file has no use for).)
    let (_field, reason) = rest
        .strip_prefix('`')
        .and_then(|r| r.split_once('`'))
        .unwrap_or_else(|| panic!("a refusal without its field: {message:?}"));
    let reason = reason.strip_prefix(':').unwrap_or(reason);
    assert!(
        !reason.trim().is_empty(),
        "a refusal without a reason: {message:?}"
    );
}
