//! [`StopRequest`]: the operator's or the system's request to stop a run (SIGINT, SIGTERM,
//! SIGHUP), set by the binary's signal listener and read by the executor at every tick of
//! every phase.
//!
//! A flag, not a future: the simulated station's clock never yields to an async runtime,
//! so a stop must be something the run loop looks at, not something it waits for. The
//! first request aborts the running step (the container is righted, the abort recorded);
//! a second SIGINT also skips the settle wait after righting.

use std::sync::atomic::{AtomicU32, AtomicU8, Ordering};

use crate::run::safety::AbortReason;

/// What asked the run to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopSignal {
    /// SIGINT (Ctrl-C).
    Interrupt,
    /// SIGTERM (systemd, docker stop).
    Terminate,
    /// SIGHUP (the terminal went away).
    Hangup,
}

impl StopSignal {
    /// The conventional exit status, 128 plus the signal's number.
    pub fn exit_status(self) -> u8 {
        match self {
            StopSignal::Interrupt => 130,
            StopSignal::Terminate => 143,
            StopSignal::Hangup => 129,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            StopSignal::Interrupt => "SIGINT",
            StopSignal::Terminate => "SIGTERM",
            StopSignal::Hangup => "SIGHUP",
        }
    }

    /// The abort reason a step stopped this way records.
    pub fn reason(self) -> AbortReason {
        match self {
            StopSignal::Interrupt => AbortReason::Interrupted,
            other => AbortReason::Stopped { signal: other.name().to_string() },
        }
    }

    fn code(self) -> u8 {
        match self {
            StopSignal::Interrupt => 1,
            StopSignal::Terminate => 2,
            StopSignal::Hangup => 3,
        }
    }

    fn from_code(code: u8) -> Option<StopSignal> {
        match code {
            1 => Some(StopSignal::Interrupt),
            2 => Some(StopSignal::Terminate),
            3 => Some(StopSignal::Hangup),
            _ => None,
        }
    }
}

/// A stop request shared between a signal listener and the run loop.
#[derive(Debug, Default)]
pub struct StopRequest {
    /// The first signal received (0: none).
    first: AtomicU8,
    /// How many requests arrived.
    count: AtomicU32,
}

impl StopRequest {
    pub const fn new() -> Self {
        StopRequest { first: AtomicU8::new(0), count: AtomicU32::new(0) }
    }

    /// Records a signal; the first one names the stop.
    pub fn request(&self, signal: StopSignal) {
        let _ = self.first.compare_exchange(0, signal.code(), Ordering::SeqCst, Ordering::SeqCst);
        self.count.fetch_add(1, Ordering::SeqCst);
    }

    /// The first signal, once one arrived.
    pub fn signal(&self) -> Option<StopSignal> {
        StopSignal::from_code(self.first.load(Ordering::SeqCst))
    }

    /// A second request (a second Ctrl-C): skip waiting for the balance to settle.
    pub fn urgent(&self) -> bool {
        self.count.load(Ordering::SeqCst) >= 2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_signal_names_the_stop_and_a_second_makes_it_urgent() {
        let stop = StopRequest::new();
        assert_eq!(stop.signal(), None);
        stop.request(StopSignal::Terminate);
        assert!(!stop.urgent());
        stop.request(StopSignal::Interrupt);
        assert_eq!(stop.signal(), Some(StopSignal::Terminate));
        assert!(stop.urgent());
        assert_eq!(StopSignal::Terminate.exit_status(), 143);
        assert_eq!(StopSignal::Terminate.reason().kind(), "stopped");
        assert_eq!(StopSignal::Interrupt.reason(), AbortReason::Interrupted);
    }
}
