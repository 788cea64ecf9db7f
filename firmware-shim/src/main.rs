//! The tandem firmware.
//!
//! On a Cortex-M (`target_os = "none"`, e.g. `thumbv7em-none-eabihf` under QEMU's `mps2-an386`) it prints
//! [`tandem_firmware::write_report`] through ARM semihosting; with the feature `controller` (the Cortex-M7
//! build, `target-cpu=cortex-m7` for its double-precision FPU, QEMU's `mps2-an500`) then exp1's first ticks
//! of the whole controller ([`tandem_firmware::controller`]) in each of its
//! [`PASSES`](tandem_firmware::controller::PASSES), with the instructions each solve and WBC step took; then
//! the stack high-water mark (cortex-m-rt paints the stack at reset), and exits through semihosting: status
//! 0 on success, 1 on any failure, panic or hard fault. On the host the same binary
//! prints the smoke report to stdout.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]

#[cfg(target_os = "none")]
mod board;

#[cfg(target_os = "none")]
mod firmware {
    use core::fmt::{self, Write};

    use cortex_m_rt::entry;
    use cortex_m_semihosting::{debug, hio};

    use crate::board::LineWriter;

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
        #[cfg(feature = "controller")]
        controller::run(&mut w)?;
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

    /// The whole controller (feature `controller`, the Cortex-M7 build): exp1's first ticks through the
    /// NMPC and both WBCs, each tick's report, and the instructions each solve and WBC step took.
    #[cfg(feature = "controller")]
    mod controller {
        use core::fmt::{self, Write};
        use core::mem::MaybeUninit;
        use core::sync::atomic::{AtomicU32, Ordering};

        use cortex_m::peripheral::syst::SystClkSource;
        use cortex_m::peripheral::{SCB, SYST};
        use cortex_m_rt::exception;
        use tandem_core::model::team::ROBOTS;
        use tandem_core::nmpc::Nmpc;
        use tandem_core::wbc::Wbc;
        use tandem_firmware::controller::{options, write_tick, Controller, Meter, Section, PASSES, TICKS};

        /// SysTick's reload: it counts down from here at the CPU clock and wraps into [`SysTick`].
        const RELOAD: u32 = 0x00ff_ffff;
        static WRAPS: AtomicU32 = AtomicU32::new(0);

        #[exception]
        fn SysTick() {
            WRAPS.fetch_add(1, Ordering::Relaxed);
        }

        /// SysTick periods elapsed since it started, wraps included (QEMU with `-icount shift=0` runs one
        /// instruction per nanosecond of virtual time, and the MPS2's 25 MHz CPU clock makes a period 40
        /// instructions; [`calibrate`] measures it).
        fn now() -> u64 {
            loop {
                let wraps = WRAPS.load(Ordering::Relaxed);
                let first = SYST::get_current();
                // A wrap not yet counted: the exception is pending while the counter has started over.
                let pending = SCB::is_pendst_pending();
                let value = SYST::get_current();
                // Retry when it wrapped between the reads (then `pending` may be from before or after).
                if value <= first && WRAPS.load(Ordering::Relaxed) == wraps {
                    let wraps = u64::from(wraps) + u64::from(pending);
                    return wraps * u64::from(RELOAD + 1) + u64::from(RELOAD - value);
                }
            }
        }

        /// Periods taken by a loop of a known instruction count (`subs` and `bne`, 2 per turn).
        fn calibrate(turns: u32) -> u64 {
            let start = now();
            // SAFETY: a register-only countdown loop: no memory access, no stack.
            unsafe {
                core::arch::asm!(
                    "2:",
                    "subs {n}, {n}, #1",
                    "bne 2b",
                    n = inout(reg) turns => _,
                    options(nomem, nostack),
                );
            }
            now() - start
        }

        struct Periods<'w, W: Write> {
            w: &'w mut W,
            pass: &'static str,
            start: u64,
            result: fmt::Result,
        }

        impl<W: Write> Meter for Periods<'_, W> {
            fn begin(&mut self) {
                self.start = now();
            }

            fn end(&mut self, section: Section, tick: u64) {
                let periods = now() - self.start;
                let name = match section {
                    Section::Solve => "solve",
                    Section::WbcStep => "wbc_step",
                };
                if self.result.is_ok() {
                    self.result = writeln!(self.w, "# periods {} {name} tick {tick}: {periods}", self.pass);
                }
            }
        }

        // The solver's workspace (512 KB, zero: in .bss, its options set before the first solve) and the
        // WBCs' (2 × 71 KB, computed from the robot: in RAM cortex-m-rt leaves alone at reset, written once
        // before use).
        static mut NMPC: Nmpc = Nmpc::BLANK;
        #[link_section = ".uninit.tandem.wbc"]
        static mut WBC: [MaybeUninit<Wbc>; ROBOTS] = [const { MaybeUninit::uninit() }; ROBOTS];

        pub fn run(w: &mut impl Write) -> fmt::Result {
            // SAFETY: the core peripherals are taken once, here; nothing else uses SysTick.
            let mut syst = unsafe { cortex_m::Peripherals::steal() }.SYST;
            syst.set_clock_source(SystClkSource::Core);
            syst.set_reload(RELOAD);
            syst.clear_current();
            syst.enable_interrupt();
            syst.enable_counter();
            // The counter reads 0 until its first reload.
            while SYST::get_current() == 0 {}
            let turns = 1_000_000;
            writeln!(
                w,
                "# calibration: {} instructions in {} periods",
                2 * turns,
                calibrate(turns)
            )?;
            let Ok(controller) = Controller::exp1() else {
                return Err(fmt::Error);
            };
            // SAFETY: `run` is called once, from `main`; these are its only references to the statics,
            // and each WBC is written before it is read.
            let (nmpc, wbc) = unsafe {
                (
                    &mut *core::ptr::addr_of_mut!(NMPC),
                    &mut *core::ptr::addr_of_mut!(WBC),
                )
            };
            for slot in wbc.iter_mut() {
                let Ok(w) = controller.wbc() else {
                    return Err(fmt::Error);
                };
                slot.write(w);
            }
            // SAFETY: both written just above.
            let wbc = unsafe { &mut *(wbc as *mut [MaybeUninit<Wbc>; ROBOTS] as *mut [Wbc; ROBOTS]) };
            for (pass, mode) in PASSES {
                writeln!(w, "# controller: exp1, {TICKS} ticks, {pass}")?;
                let Ok(mut controller) = Controller::exp1() else {
                    return Err(fmt::Error);
                };
                nmpc.options = options(mode);
                for tick in 0..TICKS {
                    let mut meter = Periods {
                        w: &mut *w,
                        pass,
                        start: 0,
                        result: Ok(()),
                    };
                    let report = controller.tick(nmpc, wbc, &mut meter);
                    meter.result?;
                    let Ok(report) = report else {
                        return Err(fmt::Error);
                    };
                    write_tick(w, pass, tick, &report)?;
                }
            }
            Ok(())
        }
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
