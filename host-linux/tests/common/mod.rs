//! Child processes for the runtime's integration tests: spawned with their output drained by threads (a
//! chatty child outgrows a pipe buffer), killed when dropped.

#![allow(dead_code)] // Each test binary uses its own part of this module.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A path the CI provides through `var`; without it the test skips, unless `CI_REQUIRE_PIN=1`.
pub fn required(path: Option<PathBuf>, what: &str) -> Option<PathBuf> {
    match path.filter(|p| p.exists()) {
        Some(p) => Some(p),
        None if std::env::var("CI_REQUIRE_PIN").as_deref() == Ok("1") => {
            panic!("{what} missing and CI_REQUIRE_PIN=1")
        }
        None => {
            eprintln!("skipping: {what} missing");
            None
        }
    }
}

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
    /// Starts `cmd` with piped standard streams.
    pub fn spawn(name: &'static str, mut cmd: Command) -> Proc {
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdin = child.stdin.take();
        let out = Some(drain(child.stdout.take().unwrap()));
        let err = Some(drain(child.stderr.take().unwrap()));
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
        let stdin = self.stdin.as_mut().expect("stdin");
        writeln!(stdin, "{line}").expect("writing to the child");
        stdin.flush().expect("flushing the child's stdin");
    }

    /// Waits for the child by the test's own clock, killing it after `limit`; returns its status and
    /// output.
    pub fn finish(&mut self, limit: Duration) -> (ExitStatus, String, String) {
        let start = Instant::now();
        drop(self.stdin.take());
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if start.elapsed() > limit {
                let _ = self.child.kill();
                let s = self.child.wait().unwrap();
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

    pub fn output(&mut self) -> (String, String) {
        (
            self.out.take().map(|h| h.join().unwrap()).unwrap_or_default(),
            self.err.take().map(|h| h.join().unwrap()).unwrap_or_default(),
        )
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
