//! Board glue shared by the firmware's binaries on a Cortex-M: semihosting output by line, and the
//! handlers that report a panic or a hard fault and halt (QEMU exits with status 1).

use core::fmt::{self, Write};

use cortex_m_rt::{exception, ExceptionFrame};
use cortex_m_semihosting::{debug, hio};

/// Batches semihosting writes by line: one host call per line instead of one per formatting fragment.
pub struct LineWriter {
    out: hio::HostStream,
    buf: [u8; 128],
    len: usize,
}

impl LineWriter {
    pub fn new(out: hio::HostStream) -> Self {
        LineWriter {
            out,
            buf: [0; 128],
            len: 0,
        }
    }

    pub fn flush(&mut self) -> fmt::Result {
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

/// Reports `args` on the host's stderr and exits with failure.
pub fn fail(args: fmt::Arguments) -> ! {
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
