//! The tandem smoke firmware.
//!
//! On a Cortex-M (`target_os = "none"`, e.g. `thumbv7em-none-eabihf` under QEMU's `mps2-an386`) it prints
//! [`tandem_firmware::write_report`] through ARM semihosting, then the stack high-water mark (cortex-m-rt
//! paints the stack at reset), and exits through semihosting: status 0 on success, 1 on any failure, panic
//! or hard fault. On the host the same binary prints the report to stdout.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(target_os = "none")]
mod firmware {
    use core::fmt::{self, Write};

    use cortex_m_rt::{entry, exception, ExceptionFrame};
    use cortex_m_semihosting::{debug, hio};

    /// Batches semihosting writes by line: one host call per line instead of one per formatting fragment.
    struct LineWriter {
        out: hio::HostStream,
        buf: [u8; 128],
        len: usize,
    }

    impl LineWriter {
        fn new(out: hio::HostStream) -> Self {
            LineWriter {
                out,
                buf: [0; 128],
                len: 0,
            }
        }

        fn flush(&mut self) -> fmt::Result {
            let r = self.out.write_all(&self.buf[..self.len]).map_err(|_| fmt::Error);
            self.len = 0;
            r
        }
    }

    impl Write for LineWriter {
        fn write_str(&mut self, s: &str) -> fmt::Result {
            for &b in s.as_bytes() {
                if self.len == self.buf.len() {
                    self.flush()?;
                }
                self.buf[self.len] = b;
                self.len += 1;
                if b == b'\n' {
                    self.flush()?;
                }
            }
            Ok(())
        }
    }

    extern "C" {
        // From cortex-m-rt's link.x: the stack grows down from `_stack_start` to at most `_stack_end`.
        static _stack_start: u32;
        static _stack_end: u32;
    }

    /// Bytes of stack ever used, and the stack's size, from the paint cortex-m-rt laid at reset.
    fn stack_high_water() -> (usize, usize) {
        const PAINT: u32 = 0xcccc_cccc;
        // Only the addresses of the linker symbols are taken (safe since Rust 1.82).
        let (lo, hi) = (
            core::ptr::addr_of!(_stack_end) as usize,
            core::ptr::addr_of!(_stack_start) as usize,
        );
        let mut p = lo;
        // SAFETY: `[lo, hi)` is RAM reserved for the stack by the linker script, word aligned; reading it
        // has no side effects.
        while p < hi && unsafe { core::ptr::read_volatile(p as *const u32) } == PAINT {
            p += 4;
        }
        (hi - p, hi - lo)
    }

    fn run() -> fmt::Result {
        let out = hio::hstdout().map_err(|_| fmt::Error)?;
        let mut w = LineWriter::new(out);
        writeln!(w, "# tandem-firmware smoke report")?;
        tandem_firmware::write_report(&mut w)?;
        let (used, size) = stack_high_water();
        writeln!(w, "# stack_high_water_bytes: {used} of {size}")?;
        writeln!(w, "# done")?;
        w.flush()
    }

    #[entry]
    fn main() -> ! {
        let status = match run() {
            Ok(()) => debug::EXIT_SUCCESS,
            Err(_) => debug::EXIT_FAILURE,
        };
        debug::exit(status);
        loop {
            cortex_m::asm::wfi();
        }
    }

    fn fail(args: fmt::Arguments) -> ! {
        if let Ok(mut e) = hio::hstderr() {
            let _ = e.write_fmt(args);
        }
        debug::exit(debug::EXIT_FAILURE);
        loop {
            cortex_m::asm::wfi();
        }
    }

    #[exception]
    unsafe fn HardFault(ef: &ExceptionFrame) -> ! {
        fail(format_args!("hard fault: {ef:?}\n"))
    }

    #[panic_handler]
    fn panic(info: &core::panic::PanicInfo) -> ! {
        fail(format_args!("panic: {info}\n"))
    }
}

#[cfg(not(target_os = "none"))]
fn main() -> std::process::ExitCode {
    let mut report = String::new();
    match tandem_firmware::write_report(&mut report) {
        Ok(()) => {
            print!("{report}");
            std::process::ExitCode::SUCCESS
        }
        Err(_) => {
            eprint!("{report}");
            eprintln!("tandem-firmware: the report failed");
            std::process::ExitCode::FAILURE
        }
    }
}
