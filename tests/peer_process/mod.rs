//! A peer process for the interop tests: killed when dropped, its stdout lines on a
//! channel, and every wait on it bounded by [`WATCHDOG`] so a stuck peer fails the test
//! instead of hanging the suite. Each test crate uses a different part of it.
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// Longest wait for anything a peer should do promptly.
pub const WATCHDOG: Duration = Duration::from_secs(30);

/// A child process killed when dropped, with its stdout lines on a channel.
pub struct Peer {
    pub name: String,
    pub child: Child,
    lines: Receiver<String>,
    /// Held open: peers that exit on stdin EOF exit when the test dies.
    stdin: Option<ChildStdin>,
}

impl Peer {
    pub fn spawn(name: &str, command: &mut Command) -> Peer {
        let mut child = command
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdout = child.stdout.take().expect("stdout is piped");
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    return;
                }
            }
        });
        let stdin = child.stdin.take();
        Peer { name: name.into(), child, lines, stdin }
    }

    /// The next stdout line, failing the test after `WATCHDOG`.
    pub fn line(&mut self) -> String {
        match self.lines.recv_timeout(WATCHDOG) {
            Ok(line) => line,
            Err(RecvTimeoutError::Timeout) => {
                panic!("{} printed nothing within {WATCHDOG:?}", self.name)
            }
            Err(RecvTimeoutError::Disconnected) => {
                panic!("{} exited: {:?}", self.name, self.child.wait())
            }
        }
    }

    /// Stdout lines up to and including one that `is_last` accepts, within the watchdog.
    pub fn lines_until(&mut self, is_last: impl Fn(&str) -> bool) -> Vec<String> {
        let deadline = Instant::now() + WATCHDOG;
        let mut out = Vec::new();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    let last = is_last(&line);
                    out.push(line);
                    if last {
                        return out;
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    panic!("{} not ready within {WATCHDOG:?}: {out:?}", self.name)
                }
                Err(RecvTimeoutError::Disconnected) => {
                    panic!("{} exited: {:?} after {out:?}", self.name, self.child.try_wait())
                }
            }
        }
    }

    /// Everything the process prints until it closes its stdout, failing the test if that
    /// takes longer than `watchdog`.
    pub fn output_until_closed(&mut self, watchdog: Duration) -> String {
        let deadline = Instant::now() + watchdog;
        let mut out = String::new();
        loop {
            match self.lines.recv_timeout(Duration::from_millis(100)) {
                Ok(line) => {
                    out.push_str(&line);
                    out.push('\n');
                }
                Err(RecvTimeoutError::Disconnected) => return out,
                Err(RecvTimeoutError::Timeout) => {}
            }
            assert!(
                Instant::now() < deadline,
                "{} ran past {watchdog:?}; printed {out}",
                self.name
            );
        }
    }

    pub fn send_line(&mut self, line: &str) {
        let stdin = self.stdin.as_mut().expect("stdin is piped");
        writeln!(stdin, "{line}").and_then(|()| stdin.flush()).expect("peer stdin");
    }

    /// Waits for the process to exit, killing it after `WATCHDOG`.
    pub fn wait(&mut self) -> ExitStatus {
        let deadline = Instant::now() + WATCHDOG;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return status;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("{} ran past its watchdog", self.name);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        self.kill();
    }
}
