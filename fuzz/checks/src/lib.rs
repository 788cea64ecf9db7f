//! What the fuzz targets check of the core's wire decoders and of the text parsers (scenario and
//! configuration files, instance and result files), once, for two callers: the libFuzzer targets
//! (`fuzz/fuzz_targets/`, built by `tools/fuzz.sh` with coverage instrumentation) and the corpus replay
//! test (`tests/tests/fuzz_corpus.rs`, which runs every file of `fuzz/corpus/<target>/` through the same
//! check in every `cargo test --workspace`, so the corpus is a regression suite wherever the tests run).
//!
//! Each check takes the raw bytes of one input and panics when a property fails. Beyond "no panic", every
//! check holds the decoders to what they promise: what decodes re-encodes to the same bytes where the
//! format is canonical (to a fixed point where it is not), and each rejection's reason is true of the bytes.
//!
//! The inputs are plain bytes in formats documented here (a CAN frame sequence is [`can::input`]'s; a
//! file's text for the parsers), not `arbitrary`'s: the corpus must stay readable by the replay test
//! whatever version of a crate reads it, and its seeds are real messages and the shipped files
//! (`the_corpus_holds_the_current_seeds` in the replay test).

pub mod can;
/// The Go2 runtime's configuration, `tandem_linux::config`: the runtime's own file compiled here, not a
/// copy. Depending on `tandem-linux` would bring rustdds and its ~95 crates into the instrumented build
/// (3 min 2 s from cold on 2 cores instead of 1 min 25 s, measured) for this one file, which needs none
/// of them.
#[path = "../../../host-linux/src/config.rs"]
#[allow(dead_code)] // what the runtime uses of it and the checks do not (`load`, `interface_address`, …)
mod config;
mod dds;
mod envelope;
mod json_files;
mod messages;
mod stream;
mod toml_files;

pub use can::link_can;
pub use dds::{dds_go2, dds_pose, dds_rpc};
pub use envelope::link_envelope;
pub use json_files::{json_instance, json_result};
pub use messages::link_messages;
pub use stream::link_stream;
pub use toml_files::{toml_config, toml_scenario};

/// A target's check of one input: it panics when a property fails.
pub type Check = fn(&[u8]);

/// Every fuzz target by name (its folder in `fuzz/corpus/`, its binary in `fuzz/fuzz_targets/`) and check.
pub const TARGETS: [(&str, Check); 11] = [
    ("link_envelope", link_envelope),
    ("link_stream", link_stream),
    ("link_can", link_can),
    ("link_messages", link_messages),
    ("dds_go2", dds_go2),
    ("dds_pose", dds_pose),
    ("dds_rpc", dds_rpc),
    ("toml_scenario", toml_scenario),
    ("toml_config", toml_config),
    ("json_instance", json_instance),
    ("json_result", json_result),
];
