//! tandem-tests: cross-crate integration tests of tandem.
//!
//! The library is empty on purpose; the tests live in `tests/`. `firmware_qemu` builds `tandem-firmware` for
//! `thumbv7em-none-eabihf`, runs it under `qemu-system-arm` and checks every number it prints against the same
//! computation done on the host.
