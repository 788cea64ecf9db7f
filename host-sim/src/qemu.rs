//! The `tandem-hil` firmware under QEMU (`qemu-system-arm`, mps2-an500): the process, its UART0 connected
//! to a loopback TCP socket of this process, and what it prints (the firmware's semihosting output), kept
//! for error messages and for the firmware's count of the frames it refused.

use anyhow::{bail, ensure, Context, Result};
use std::io::{BufRead, BufReader, Read};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The emulator and the board it runs the firmware on.
pub const QEMU: &str = "qemu-system-arm";
const BOARD: [&str; 4] = ["-cpu", "cortex-m7", "-machine", "mps2-an500"];
/// The longest the host waits for QEMU to connect its UART (wall clock).
const CONNECT_PATIENCE: Duration = Duration::from_secs(120);

/// QEMU running the firmware; stopped when dropped.
pub struct Qemu {
    child: Child,
    /// What QEMU printed, collected by a thread.
    console: Arc<Mutex<String>>,
    reader: Option<JoinHandle<()>>,
}

impl Qemu {
    /// Starts QEMU on `elf`; it and the socket its UART0 connected.
    pub fn start(elf: &Path) -> Result<(Qemu, TcpStream)> {
        let listener = TcpListener::bind("127.0.0.1:0").context("binding a loopback port for QEMU's UART")?;
        let port = listener.local_addr()?.port();
        let mut child = Command::new(QEMU)
            .args(BOARD)
            .args(["-display", "none", "-monitor", "none"])
            .args(["-semihosting-config", "enable=on,target=native"])
            .args(["-serial", &format!("tcp:127.0.0.1:{port}")])
            .arg("-kernel")
            .arg(elf)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {QEMU} (apt-get install qemu-system-arm)"))?;
        let console = Arc::new(Mutex::new(String::new()));
        let reader = Some(collect(&mut child, &console));
        let mut qemu = Qemu {
            child,
            console,
            reader,
        };
        let stream = qemu.accept(&listener)?;
        Ok((qemu, stream))
    }

    /// Waits for QEMU to connect its UART to `listener`.
    fn accept(&mut self, listener: &TcpListener) -> Result<TcpStream> {
        listener.set_nonblocking(true)?;
        let start = Instant::now();
        loop {
            match listener.accept() {
                Ok((stream, _)) => {
                    stream.set_nonblocking(false)?;
                    return Ok(stream);
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) => return Err(e).context("accepting QEMU's UART connection"),
            }
            if let Some(status) = self.child.try_wait()? {
                std::thread::sleep(Duration::from_millis(100));
                bail!(
                    "{QEMU} exited ({status}) before connecting its UART:\n{}",
                    self.printed()
                );
            }
            ensure!(
                start.elapsed() < CONNECT_PATIENCE,
                "{QEMU} did not connect its UART within {} s",
                CONNECT_PATIENCE.as_secs()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn printed(&self) -> String {
        self.console.lock().map(|c| c.clone()).unwrap_or_default()
    }

    /// The last lines QEMU printed, for an error message.
    pub fn console_tail(&self) -> String {
        let console = self.printed();
        let lines: Vec<&str> = console.lines().collect();
        let tail = lines[lines.len().saturating_sub(10)..].join("\n  ");
        if tail.is_empty() {
            String::new()
        } else {
            format!("; QEMU printed:\n  {tail}")
        }
    }

    /// Stops QEMU; how many frames the firmware reported refusing (its `# rejected:` lines).
    pub fn finish(&mut self) -> u64 {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        self.printed()
            .lines()
            .filter(|l| l.starts_with("# rejected:"))
            .count() as u64
    }
}

impl Drop for Qemu {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Copies QEMU's stdout and stderr into `console` until it exits.
fn collect(qemu: &mut Child, console: &Arc<Mutex<String>>) -> JoinHandle<()> {
    let pipes: Vec<Box<dyn Read + Send>> = [
        qemu.stdout.take().map(|p| Box::new(p) as Box<dyn Read + Send>),
        qemu.stderr.take().map(|p| Box::new(p) as Box<dyn Read + Send>),
    ]
    .into_iter()
    .flatten()
    .collect();
    let console = Arc::clone(console);
    std::thread::spawn(move || {
        let readers: Vec<_> = pipes
            .into_iter()
            .map(|p| {
                let console = Arc::clone(&console);
                std::thread::spawn(move || {
                    for line in BufReader::new(p).lines().map_while(|l| l.ok()) {
                        if let Ok(mut c) = console.lock() {
                            c.push_str(&line);
                            c.push('\n');
                        }
                    }
                })
            })
            .collect();
        for r in readers {
            let _ = r.join();
        }
    })
}
