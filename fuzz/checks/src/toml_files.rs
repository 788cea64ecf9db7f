//! The TOML files a user writes: scenarios (`Scenario::parse`) and the Go2 runtime's configuration
//! (`tandem_linux::config::Config::parse`, its file compiled here: see the crate's `config`). The input
//! is the file's text (invalid UTF-8 replaced, as
//! `String::from_utf8_lossy` does, so that every input reaches the parser).
//!
//! Both parsers are `parse_toml` (serde, with the key of what failed) then a validation whose first check
//! is the table of ranges (`bounds`): a refusal names its key (``key `K`: …``) or, when it is about no
//! key (text that is not TOML), the line and column, and gives a reason; a value outside its range is
//! refused naming that key, the value and the range; an accepted file has every number inside its range,
//! every number of the text in the table and read as written, and serializes to a file that parses to the
//! same value.

use std::fmt::Debug;

use crate::config::Config;
use serde::de::DeserializeOwned;
use serde::Serialize;
use tandem_core::model::problem::MAX_OBSTACLES;
use tandem_mission::scenario::{number_paths, parse_toml, value_at, KeyRange, Scenario};

pub fn toml_scenario(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    check(&text, Scenario::parse, Scenario::bounds, |s, message| {
        if s.obstacles.len() > MAX_OBSTACLES {
            return Some("obstacles");
        }
        first_outside(&s.bounds(), message)?;
        // The checks between keys.
        Some(
            ["controller.rti_steps", "goal.payload_xy", "duration_s"]
                .into_iter()
                .find(|k| message.starts_with(&format!("key `{k}`: ")))
                .unwrap_or_else(|| panic!("a refusal of no check of Scenario::validate: {message:?}")),
        )
    });
}

pub fn toml_config(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    check(&text, Config::parse, Config::bounds, |c, message| {
        if c.robot.len() != 2 {
            return Some("robot");
        }
        first_outside(&c.bounds(), message)?;
        // The checks between the robots, and of a pose source.
        assert!(
            message.starts_with("key `robot`: ")
                || (0..2).any(|i| message.starts_with(&format!("key `robot[{i}].pose."))),
            "a refusal of no check of Config::validate: {message:?}"
        );
        None
    });
}

/// `parse` of `text`, held to what the parsers promise. `refused(value, message)` says which key the
/// validation of what serde read must name first (`None`: it checked the message itself).
fn check<T: Serialize + DeserializeOwned + Debug>(
    text: &str,
    parse: fn(&str) -> anyhow::Result<T>,
    bounds: fn(&T) -> Vec<(String, f64, KeyRange)>,
    refused: impl Fn(&T, &str) -> Option<&'static str>,
) {
    let parsed = parse(text).map_err(|e| format!("{e:#}"));
    if let Err(message) = &parsed {
        refusal(text, message);
    }
    let read = match parse_toml::<T>(text) {
        Ok(read) => read,
        Err(e) => return assert_eq!(parsed.err(), Some(format!("{e:#}"))),
    };
    let value = match parsed {
        Ok(value) => value,
        Err(message) => {
            if let Some(key) = refused(&read, &message) {
                assert!(
                    message.starts_with(&format!("key `{key}`: ")),
                    "refused, but not for `{key}`: {message:?}"
                );
            }
            return;
        }
    };
    assert_eq!(
        format!("{value:?}"),
        format!("{read:?}"),
        "validation changed the value"
    );
    let rows = bounds(&value);
    for (key, v, range) in &rows {
        assert!(range.contains(*v), "accepted `{key}` = {v} outside {range}");
    }
    // Every number of the text has a range (a scenario's `seed` takes any value), and is what was read.
    let mut doc: toml::Value = toml::from_str(text).expect("accepted text is a TOML document");
    let mut read = toml::Value::try_from(&value).expect("an accepted value serializes");
    for path in number_paths(&doc) {
        assert!(
            path == "seed" || rows.iter().any(|(key, _, _)| *key == path),
            "`{path}` was accepted and has no range"
        );
        let written = number(value_at(&mut doc, &path));
        assert_eq!(
            number(value_at(&mut read, &path)),
            written,
            "`{path}` = {written:?} was read as another number"
        );
    }
    // Serialized and parsed again: the same value, and the same text once more.
    let once =
        toml::to_string(&value).unwrap_or_else(|e| panic!("an accepted value does not serialize: {e}"));
    let again = parse(&once).unwrap_or_else(|e| panic!("its serialization is refused: {e:#}\n{once}"));
    assert_eq!(
        format!("{again:?}"),
        format!("{value:?}"),
        "serialized and parsed again, the value changed:\n{once}"
    );
    assert_eq!(toml::to_string(&again).unwrap(), once);
}

/// With a key outside its range, the refusal is the first such key's, naming the value and the range (as
/// [`KeyRange::check`] words it); `None` then, else `Some(())`.
fn first_outside(rows: &[(String, f64, KeyRange)], message: &str) -> Option<()> {
    let Some((key, v, range)) = rows.iter().find(|(_, v, range)| !range.contains(*v)) else {
        return Some(());
    };
    let expected = format!("{:#}", range.check(key, *v).unwrap_err());
    assert!(expected.starts_with(&format!("key `{key}`: ")) && expected.contains(" is outside "));
    assert_eq!(message, expected, "`{key}` = {v} is outside {range}");
    None
}

/// A refusal names a key (``key `K`: reason``) or, for text that is about no key, a place in the text
/// (`line L, column C: reason`); the reason is never empty.
fn refusal(text: &str, message: &str) {
    let reason = if let Some(rest) = message.strip_prefix("key `") {
        let (key, reason) = rest
            .split_once("`: ")
            .unwrap_or_else(|| panic!("a refusal without its key: {message:?}"));
        assert_ne!(key, ".", "a refusal about no key without its place: {message:?}");
        reason
    } else {
        let (line, column, reason) =
            place(message).unwrap_or_else(|| panic!("a refusal naming neither key nor place: {message:?}"));
        let lines: Vec<&str> = text.split('\n').collect();
        assert!(
            (1..=lines.len()).contains(&line),
            "line {line} of {}: {message:?}",
            lines.len()
        );
        let width = lines[line - 1].chars().count();
        assert!(
            (1..=width + 1).contains(&column),
            "column {column} of {width}: {message:?}"
        );
        reason
    };
    assert!(
        !reason.trim().is_empty(),
        "a refusal without a reason: {message:?}"
    );
}

/// `line L, column C: reason` split.
fn place(message: &str) -> Option<(usize, usize, &str)> {
    let (line, rest) = message.strip_prefix("line ")?.split_once(", column ")?;
    let (column, reason) = rest.split_once(": ")?;
    Some((line.parse().ok()?, column.parse().ok()?, reason))
}

/// A number of a TOML document (an integer as the `f64` a key of either kind holds it as).
fn number(v: Option<&mut toml::Value>) -> Option<f64> {
    match v? {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(x) => Some(*x),
        _ => None,
    }
}
