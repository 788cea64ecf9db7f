//! The controller on the board in the loop (`tandem-sim run SCENARIO --controller firmware`): on a
//! Cortex-M7 (QEMU's `mps2-an500`, UART0 a loopback socket to the host) it serves the link with
//! [`tandem_firmware::hil::Server`] — COBS frames in and out over the UART, one answer per state — until
//! the host stops QEMU. A frame it rejects (COBS, CRC, version, body) is reported on semihosting's stderr
//! as `# rejected: REASON`, and the server waits for the next.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(target_os = "none")]
#[path = "../board.rs"]
mod board;

#[cfg(target_os = "none")]
mod firmware {
    use core::fmt::Write;

    use cortex_m_rt::entry;
    use cortex_m_semihosting::hio;
    use tandem_core::nmpc::Nmpc;
    use tandem_core::wire::link::cobs::{self, StreamDecoder};
    use tandem_core::wire::link::MAX_FRAME;
    use tandem_firmware::hil::Server;

    use crate::board::{fail, LineWriter};

    /// The MPS2's UART0 (ARM's CMSDK APB UART) and the registers used.
    const UART0: usize = 0x4000_4000;
    const DATA: usize = 0x00;
    const STATE: usize = 0x04;
    const CTRL: usize = 0x08;
    const BAUDDIV: usize = 0x10;
    /// STATE: the transmit buffer is full, the receive buffer holds a byte.
    const TX_FULL: u32 = 1;
    const RX_FULL: u32 = 2;
    /// CTRL: transmitter and receiver on.
    const TX_RX_ENABLE: u32 = 3;

    fn read(reg: usize) -> u32 {
        // SAFETY: a register of the MPS2's UART0, mapped at this address on every MPS2 board.
        unsafe { core::ptr::read_volatile((UART0 + reg) as *const u32) }
    }

    fn write(reg: usize, value: u32) {
        // SAFETY: as in `read`.
        unsafe { core::ptr::write_volatile((UART0 + reg) as *mut u32, value) }
    }

    fn receive() -> u8 {
        while read(STATE) & RX_FULL == 0 {}
        read(DATA) as u8
    }

    fn transmit(bytes: &[u8]) {
        for &b in bytes {
            while read(STATE) & TX_FULL != 0 {}
            write(DATA, u32::from(b));
        }
    }

    // The solver's 512 KB workspace, zero in .bss; the host's setup gives its options.
    static mut NMPC: Nmpc = Nmpc::BLANK;

    #[entry]
    fn main() -> ! {
        let Ok(out) = hio::hstderr() else {
            fail(format_args!("no semihosting stderr\n"))
        };
        let mut log = LineWriter::new(out);
        // The divider of a 25 MHz clock for 115200 baud; QEMU's UART moves bytes as fast as its socket.
        write(BAUDDIV, 217);
        write(CTRL, TX_RX_ENABLE);
        // SAFETY: `main` runs once and never returns; this is the only reference to the static.
        let nmpc = unsafe { &mut *core::ptr::addr_of_mut!(NMPC) };
        let mut server = Server::new();
        let mut rx = StreamDecoder::default();
        let mut envelope = [0u8; MAX_FRAME];
        let mut stuffed = [0u8; cobs::MAX_FRAMED];
        let _ = writeln!(log, "# tandem-hil: serving the link on UART0");
        loop {
            let Some(frame) = rx.push(receive()) else {
                continue;
            };
            let answer = frame.and_then(|f| server.answer(&f, nmpc, &mut envelope));
            match answer.and_then(|n| n.map(|n| cobs::frame(&envelope[..n], &mut stuffed)).transpose()) {
                Ok(Some(n)) => transmit(&stuffed[..n]),
                Ok(None) => {}
                Err(e) => {
                    let _ = writeln!(log, "# rejected: {e:?}");
                }
            }
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() -> std::process::ExitCode {
    eprintln!(
        "tandem-hil is the board's side of `tandem-sim run --controller firmware`: build it for \
         thumbv7em-none-eabihf with the controller feature (README, Firmware) and let tandem-sim start it \
         under QEMU"
    );
    std::process::ExitCode::from(2)
}
