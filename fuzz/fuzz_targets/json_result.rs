//! The fuzz target `json_result`: its checks live in `tandem_fuzz_checks`, which the corpus replay test runs too.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| tandem_fuzz_checks::json_result(data));
