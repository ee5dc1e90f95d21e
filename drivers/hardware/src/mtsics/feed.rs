//! Where a simulated balance's pan load comes from when another process pours onto it.
//!
//! - The load feed: a TCP line stream of `<time_s> <pan_load_g>\n` that a simulated arm
//!   process publishes; the balance connects to it as a client ([`follow_feed`]) and
//!   reconnects when it goes away, so either process may start first.
//! - The control port, for tests and people: a TCP server ([`serve_control`]) taking
//!   `load <grams>` (answered `ok`), and `status` (answered
//!   `load <g> net <g> <stable|dynamic|overload|underload>`).
//!
//! The line parsers are pure and tested on their own; a bad line is answered or logged and
//! skipped, never fatal.

use std::time::Duration;

use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};

use super::error::MtSicsError;
use super::server::SharedBalance;
use quama_station::scale::WeightStatus;

/// Longest feed or control line accepted.
const MAX_LINE: usize = 256;

/// A feed or control line that does not parse; the server answers or logs it and goes on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LineError {
    #[error("expected `<time_s> <pan_load_g>`, got {line:?}")]
    FeedShape { line: String },
    #[error("{field} {text:?} is not a finite number")]
    NotFinite { field: &'static str, text: String },
    #[error("load needs a finite number of grams, got {text:?}")]
    LoadGrams { text: String },
    #[error("expected `load <grams>` or `status`, got {line:?}")]
    ControlShape { line: String },
}

/// Parses `<time_s> <pan_load_g>`.
pub fn parse_feed_line(line: &str) -> Result<(f64, f64), LineError> {
    let mut fields = line.split_whitespace();
    let (Some(time), Some(load), None) = (fields.next(), fields.next(), fields.next()) else {
        return Err(LineError::FeedShape { line: line.to_string() });
    };
    let number = |text: &str, field: &'static str| -> Result<f64, LineError> {
        text.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| LineError::NotFinite { field, text: text.to_string() })
    };
    Ok((number(time, "time_s")?, number(load, "pan_load_g")?))
}

/// Parses `<time_s> <pan_load_g>` or `<time_s> <pan_load_g> <tilt_deg> <target_tilt_deg>`
/// (the arm's tilt and commanded tilt, which fault triggers follow).
#[allow(clippy::type_complexity)]
pub fn parse_feed_line_with_arm(line: &str) -> Result<(f64, f64, Option<(f64, f64)>), LineError> {
    let fields: Vec<&str> = line.split_whitespace().collect();
    let number = |text: &str, field: &'static str| -> Result<f64, LineError> {
        text.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| LineError::NotFinite { field, text: text.to_string() })
    };
    match fields[..] {
        [time, load] => Ok((number(time, "time_s")?, number(load, "pan_load_g")?, None)),
        [time, load, tilt, target] => Ok((
            number(time, "time_s")?,
            number(load, "pan_load_g")?,
            Some((number(tilt, "tilt_deg")?, number(target, "target_tilt_deg")?)),
        )),
        _ => Err(LineError::FeedShape { line: line.to_string() }),
    }
}

/// A line of the control port.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControlCommand {
    Load { grams: f64 },
    Status,
}

pub fn parse_control_line(line: &str) -> Result<ControlCommand, LineError> {
    let fields: Vec<&str> = line.split_whitespace().collect();
    match fields[..] {
        ["load", grams] => grams
            .parse::<f64>()
            .ok()
            .filter(|g| g.is_finite())
            .map(|grams| ControlCommand::Load { grams })
            .ok_or_else(|| LineError::LoadGrams { text: grams.to_string() }),
        ["status"] => Ok(ControlCommand::Status),
        _ => Err(LineError::ControlShape { line: line.to_string() }),
    }
}

/// Follows the load feed at `address` forever, reconnecting every `retry` while it is down.
pub async fn follow_feed(address: String, balance: SharedBalance, retry: Duration) {
    loop {
        match TcpStream::connect(&address).await {
            Ok(stream) => {
                tracing::info!(%address, "following the pan-load feed");
                let mut lines = BufReader::new(stream);
                let mut line = String::new();
                loop {
                    line.clear();
                    match read_bounded_line(&mut lines, &mut line).await {
                        Ok(true) => match parse_feed_line_with_arm(line.trim_end()) {
                            Ok((time_s, load_g, arm)) => {
                                balance.apply_feed(time_s, load_g);
                                if let Some((tilt_deg, target_deg)) = arm {
                                    balance.observe_arm(time_s, tilt_deg, target_deg);
                                }
                            }
                            Err(error) => tracing::warn!(%address, %error, "bad feed line skipped"),
                        },
                        Ok(false) => break,
                        Err(error) => {
                            tracing::warn!(%address, %error, "feed read failed");
                            break;
                        }
                    }
                }
            }
            Err(error) => tracing::debug!(%address, %error, "feed not reachable yet"),
        }
        tokio::time::sleep(retry).await;
    }
}

/// Reads one line of at most [`MAX_LINE`] bytes; `Ok(false)` at EOF.
async fn read_bounded_line<R: tokio::io::AsyncBufRead + Unpin>(
    reader: &mut R,
    line: &mut String,
) -> std::io::Result<bool> {
    let mut limited = reader.take(MAX_LINE as u64);
    let n = limited.read_line(line).await?;
    if n == 0 {
        return Ok(false);
    }
    if !line.ends_with('\n') && n >= MAX_LINE {
        return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, "line too long"));
    }
    Ok(true)
}

/// The control port's answer to one line.
pub fn control_reply(line: &str, balance: &SharedBalance) -> String {
    match parse_control_line(line) {
        Ok(ControlCommand::Load { grams }) => {
            balance.set_pan_load_g(grams);
            "ok".into()
        }
        Ok(ControlCommand::Status) => {
            let reading = balance.reading();
            let status = match reading.status {
                WeightStatus::Stable => "stable",
                WeightStatus::Dynamic => "dynamic",
                WeightStatus::Overload => "overload",
                WeightStatus::Underload => "underload",
            };
            format!("load {} net {} {status}", balance.pan_load_g(), reading.net_g)
        }
        Err(error) => format!("error: {error}"),
    }
}

/// Serves the control port forever.
pub async fn serve_control(
    listener: TcpListener,
    balance: SharedBalance,
) -> Result<(), MtSicsError> {
    loop {
        let (stream, _) = listener
            .accept()
            .await
            .map_err(|e| MtSicsError::io("accepting a control client", &e))?;
        let balance = balance.clone();
        tokio::spawn(async move {
            let (read, mut write) = stream.into_split();
            let mut reader = BufReader::new(read);
            let mut line = String::new();
            loop {
                line.clear();
                if !matches!(read_bounded_line(&mut reader, &mut line).await, Ok(true)) {
                    return;
                }
                let reply = control_reply(line.trim(), &balance) + "\n";
                if write.write_all(reply.as_bytes()).await.is_err() {
                    return;
                }
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_feed_lines() {
        assert_eq!(parse_feed_line("12.5 30.25\n"), Ok((12.5, 30.25)));
        assert_eq!(parse_feed_line("  0 -1e-3 "), Ok((0.0, -0.001)));
        for bad in ["", "1", "1 2 3", "a 2", "1 nan", "1 inf"] {
            assert!(parse_feed_line(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn parses_feed_lines_with_the_arms_tilt() {
        assert_eq!(parse_feed_line_with_arm("1 2"), Ok((1.0, 2.0, None)));
        assert_eq!(parse_feed_line_with_arm("1 2 30 0"), Ok((1.0, 2.0, Some((30.0, 0.0)))));
        for bad in ["1 2 3", "1 2 3 4 5", "1 2 x 0", "1 2 30 inf"] {
            assert!(parse_feed_line_with_arm(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn parses_control_lines() {
        assert_eq!(parse_control_line("load 12.5"), Ok(ControlCommand::Load { grams: 12.5 }));
        assert_eq!(parse_control_line("status"), Ok(ControlCommand::Status));
        for bad in ["", "load", "load x", "load 1 2", "weigh 3", "load NaN"] {
            assert!(parse_control_line(bad).is_err(), "{bad:?}");
        }
    }
}
