//! The fuzz target `toml_config`: its checks live in `tandem_fuzz_checks`, which the corpus replay test runs too.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| tandem_fuzz_checks::toml_config(data));
