//! [`ReplayBus`]: a candump log played back as a CAN bus, so a recorded session (ours or
//! python-can's) can stand in for a load cell.
//!
//! Only what the bus delivered is played: lines marked `R` or unmarked; `T` lines (what the
//! recording driver itself sent) and error frames are skipped, and so are other channels when
//! a channel is chosen. [`Pacing::RealTime`] keeps the log's spacing (the first frame comes at
//! once), [`Pacing::AsFastAsRead`] hands frames out as fast as they are asked for. The end of
//! the log is [`CanError::Disconnected`], as a balance that has gone away. A bad log line is
//! an error for that `recv`; the next continues after it. Sending is refused: a log is
//! read-only (configure the load cell with software tare and no NMT start for replay).

use std::io::BufRead;
use std::path::Path;

use async_trait::async_trait;
use tokio::time::Instant;

use super::bus::CanBus;
use super::candump::{Direction, LogFrame, LogReader, LogRecord};
use super::error::CanError;
use super::frame::CanFrame;

/// How fast a log plays.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Pacing {
    RealTime,
    AsFastAsRead,
}

pub struct ReplayBus {
    reader: LogReader<Box<dyn BufRead + Send>>,
    channel: Option<String>,
    pacing: Pacing,
    /// Log time and wall time of the first frame played.
    origin: Option<(u64, Instant)>,
    /// The next frame, held across a cancelled `recv` while its time has not come.
    pending: Option<(u64, CanFrame)>,
}

impl ReplayBus {
    /// Plays the log at `path`.
    pub fn open(path: &Path, channel: Option<&str>, pacing: Pacing) -> Result<Self, CanError> {
        let file = std::fs::File::open(path).map_err(|e| CanError::InterfaceUnavailable {
            backend: "replay",
            interface: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Ok(Self::from_reader(Box::new(std::io::BufReader::new(file)), channel, pacing))
    }

    /// Plays a log from any reader (tests, stdin).
    pub fn from_reader(
        input: Box<dyn BufRead + Send>,
        channel: Option<&str>,
        pacing: Pacing,
    ) -> Self {
        ReplayBus {
            reader: LogReader::new(input),
            channel: channel.map(str::to_string),
            pacing,
            origin: None,
            pending: None,
        }
    }

    fn plays(&self, record: &LogRecord) -> Option<CanFrame> {
        let LogFrame::Can(frame) = record.frame else { return None };
        let channel_ok = self.channel.as_ref().is_none_or(|c| *c == record.channel);
        (channel_ok && record.direction != Some(Direction::Tx)).then_some(frame)
    }

    /// The next playable record, from the log.
    fn next_playable(&mut self) -> Result<(u64, CanFrame), CanError> {
        loop {
            match self.reader.next() {
                None => {
                    return Err(CanError::Disconnected {
                        backend: "replay",
                        detail: format!("end of the log after line {}", self.reader.line_no()),
                    })
                }
                Some(Err(e)) => return Err(e.into()),
                Some(Ok(record)) => {
                    if let Some(frame) = self.plays(&record) {
                        return Ok((record.timestamp_us, frame));
                    }
                }
            }
        }
    }
}

#[async_trait]
impl CanBus for ReplayBus {
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        let (stamp_us, frame) = match self.pending {
            Some(next) => next,
            None => {
                let next = self.next_playable()?;
                *self.pending.insert(next)
            }
        };
        if self.pacing == Pacing::RealTime {
            let (origin_us, origin_at) = *self.origin.get_or_insert((stamp_us, Instant::now()));
            // A log whose time runs backwards plays those frames at once.
            let offset = std::time::Duration::from_micros(stamp_us.saturating_sub(origin_us));
            tokio::time::sleep_until(origin_at + offset).await;
        }
        self.pending = None;
        Ok(frame)
    }

    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        Err(CanError::Unsupported {
            backend: "replay",
            what: format!("sending {frame} onto a replayed log"),
        })
    }
}
