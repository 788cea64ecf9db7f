//! What tandem's integration tests share, whatever crate they test: where the workspace is, the Python
//! virtual environment of the reference tools and protocol peers (`tools/setup-venv.sh`), and child
//! processes with their output drained while they run.
//!
//! A test that needs the venv or a binary CI builds skips with a note where it is missing, and fails
//! instead under `CI_REQUIRE_PIN=1`, which CI sets: there the cross-checks must run.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The workspace's root folder.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("testkit/ lives inside the workspace")
        .to_path_buf()
}

/// The file of the shipped scenario `name` (`host-sim/scenarios/<name>.toml`).
pub fn shipped_scenario(name: &str) -> PathBuf {
    root().join("host-sim/scenarios").join(format!("{name}.toml"))
}

/// Whether CI asked for every cross-check to run (`CI_REQUIRE_PIN=1`).
pub fn ci_requires_all() -> bool {
    std::env::var("CI_REQUIRE_PIN").as_deref() == Ok("1")
}

/// `None` after a note that `what` is missing, or a failure under `CI_REQUIRE_PIN=1`.
pub fn missing<T>(what: &str) -> Option<T> {
    assert!(!ci_requires_all(), "CI_REQUIRE_PIN=1: {what} missing");
    eprintln!("skipping: {what} missing");
    None
}

/// The venv's Python if it imports `module`.
pub fn venv_python(module: &str) -> Option<PathBuf> {
    let python = root().join(".venv/bin/python");
    let ok = Command::new(&python)
        .args(["-c", &format!("import {module}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        Some(python)
    } else {
        missing(&format!(
            "{} with {module} (bash tools/setup-venv.sh)",
            python.display()
        ))
    }
}

/// A file named by environment variable `var` (one CI provides), if it exists.
pub fn file_from_env(var: &str, what: &str) -> Option<PathBuf> {
    match std::env::var_os(var).map(PathBuf::from).filter(|p| p.exists()) {
        Some(p) => Some(p),
        None => missing(&format!("{var} ({what})")),
    }
}

/// `CYCLONEDDS_URI` of a CycloneDDS peer pinned to `lo` with multicast off (tools/cyclonedds-lo.xml).
pub fn cyclone_loopback() -> String {
    format!("file://{}", root().join("tools/cyclonedds-lo.xml").display())
}

/// A child process with piped standard streams, its output drained by threads (a chatty child outgrows a
/// pipe buffer), killed when dropped.
pub struct Proc {
    pub name: &'static str,
    pub child: Child,
    stdin: Option<ChildStdin>,
    out: Option<JoinHandle<String>>,
    err: Option<JoinHandle<String>>,
}

fn drain(mut r: impl Read + Send + 'static) -> JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        let _ = r.read_to_string(&mut s);
        s
    })
}

impl Proc {
    /// Starts `cmd`.
    pub fn spawn(name: &'static str, mut cmd: Command) -> Proc {
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdin = child.stdin.take();
        let out = child.stdout.take().map(drain);
        let err = child.stderr.take().map(drain);
        Proc {
            name,
            child,
            stdin,
            out,
            err,
        }
    }

    /// Writes `line` to the child's standard input.
    pub fn type_line(&mut self, line: &str) {
        let stdin = self.stdin.as_mut().expect("the child's stdin is closed");
        writeln!(stdin, "{line}").expect("writing to the child");
        stdin.flush().expect("flushing the child's stdin");
    }

    /// Whether the child has exited, and how.
    pub fn exited(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().expect("the child's status")
    }

    /// Closes the child's stdin and waits for it by the test's own clock, killing it and failing after
    /// `limit`; returns its status and output.
    pub fn finish(&mut self, limit: Duration) -> (ExitStatus, String, String) {
        let start = Instant::now();
        drop(self.stdin.take());
        let status = loop {
            if let Some(s) = self.exited() {
                break s;
            }
            if start.elapsed() > limit {
                let _ = self.child.kill();
                let s = self.child.wait().expect("the child's status");
                let (out, err) = self.output();
                panic!(
                    "{} did not finish within {limit:?} ({s})\nstdout:\n{out}\nstderr:\n{err}",
                    self.name
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let (out, err) = self.output();
        (status, out, err)
    }

    /// What the child printed (once it has closed its streams; empty the second time).
    pub fn output(&mut self) -> (String, String) {
        let join =
            |h: Option<JoinHandle<String>>| h.map(|h| h.join().unwrap_or_default()).unwrap_or_default();
        (join(self.out.take()), join(self.err.take()))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
