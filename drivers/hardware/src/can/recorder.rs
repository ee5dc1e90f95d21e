//! [`RecordingBus`]: wraps any [`CanBus`] and writes its traffic as a candump log
//! (`R` for frames received, `T` for frames sent) that python-can and `candump`'s tools read.
//!
//! Each line is flushed as it is written, so a crash loses no traffic already seen. Times
//! are the host's Unix time, as candump writes them; a failure to write the log is an error
//! of the bus call that caused it (a recording that silently stops is worse than none).

use std::io::Write;
use std::time::{SystemTime, UNIX_EPOCH};

use async_trait::async_trait;

use super::bus::CanBus;
use super::candump::{Direction, LogFrame, LogRecord, LogWriter};
use super::error::CanError;
use super::frame::CanFrame;

pub struct RecordingBus<B, W: Write> {
    inner: B,
    writer: LogWriter<W>,
    channel: String,
}

impl<B: CanBus, W: Write + Send> RecordingBus<B, W> {
    /// Records `inner`'s traffic to `output`, naming the channel `channel` in each line.
    pub fn new(inner: B, output: W, channel: &str) -> Self {
        RecordingBus { inner, writer: LogWriter::new(output), channel: channel.to_string() }
    }

    pub fn into_parts(self) -> (B, W) {
        (self.inner, self.writer.into_inner())
    }

    fn record(&mut self, frame: &CanFrame, direction: Direction) -> Result<(), CanError> {
        let timestamp_us =
            SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64);
        let record = LogRecord {
            timestamp_us,
            channel: self.channel.clone(),
            frame: LogFrame::Can(*frame),
            direction: Some(direction),
        };
        self.writer.write(&record)?;
        self.writer.flush()?;
        Ok(())
    }
}

#[async_trait]
impl<B: CanBus, W: Write + Send> CanBus for RecordingBus<B, W> {
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        let frame = self.inner.recv().await?;
        self.record(&frame, Direction::Rx)?;
        Ok(frame)
    }

    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        self.inner.send(frame).await?;
        self.record(frame, Direction::Tx)
    }
}
