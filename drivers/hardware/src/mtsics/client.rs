//! [`MtSicsClient`]: MT-SICS commands over any byte stream (TCP socket, serial bridge, pty,
//! or an in-memory duplex in tests).
//!
//! One command is in flight at a time, which the `&mut self` of every method enforces: the
//! client writes a command, then reads lines until one answers it. A reply "answers" a
//! command when its identifier is one the command may get, and here the client tolerates
//! what emulators do differently from real balances: `SI` answered as `SI S ...` (real
//! balances say `S S ...`), `S` answered `S D` at once instead of waiting for stability (the
//! reading comes back as [`Weighing::Dynamic`]), `ZI` answered `ZI A`, `I1`/`I2` swapped
//! (either identifier answers `I2`), lines ended by CR only (see [`super::codec`]). Lines
//! that answer nothing (a streamed weight still in flight after `@`) are skipped, a bounded
//! number of times.
//!
//! Every read has a deadline, so a stalled balance gives [`MtSicsError::Timeout`] and a
//! closed link [`MtSicsError::Disconnected`], never a hang. After a timeout the late reply
//! may still arrive and would be taken for the answer to the next command, so the next
//! command first resynchronises the link with `@` (reset, which aborts pending commands and
//! is answered `I4 A "<serial>"`). A reset also clears the tare on real balances: a caller
//! that tared must tare again after a timeout.

use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::time::Instant;

use super::codec::{encode_command, LineDecoder};
use super::error::MtSicsError;
use super::reply::{parse_reply, to_grams, Body, LineError, Reply, Status};

/// How long the client waits for the balance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClientConfig {
    /// For commands the balance answers at once (`SI`, `TI`, `ZI`, `@`, `I2`, `I4`) and for
    /// each line of an `SIR` stream.
    pub reply_timeout: Duration,
    /// For commands that wait for stability (`S`, `T`, `Z`); a balance gives up on its own
    /// after a model-specific time and answers `I`.
    pub stable_timeout: Duration,
}

impl Default for ClientConfig {
    fn default() -> Self {
        ClientConfig {
            reply_timeout: Duration::from_secs(2),
            stable_timeout: Duration::from_secs(15),
        }
    }
}

/// A weight reply as a typed state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Weighing {
    Stable { grams: f64 },
    Dynamic { grams: f64 },
    Overload,
    Underload,
}

/// Lines that answer nothing, skipped while waiting for a reply before giving up.
const MAX_STRAY_LINES: usize = 64;

/// An MT-SICS client over the byte stream `T`.
#[derive(Debug)]
pub struct MtSicsClient<T> {
    io: T,
    decoder: LineDecoder,
    config: ClientConfig,
    streaming: bool,
    /// A command timed out; its late reply may still come.
    needs_resync: bool,
}

impl<T: AsyncRead + AsyncWrite + Unpin + Send> MtSicsClient<T> {
    pub fn new(io: T, config: ClientConfig) -> Self {
        MtSicsClient {
            io,
            decoder: LineDecoder::new(),
            config,
            streaming: false,
            needs_resync: false,
        }
    }

    pub fn config(&self) -> &ClientConfig {
        &self.config
    }

    /// Whether an `SIR` stream is running.
    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// `S`: the stable weight (the balance waits for stability).
    pub async fn weight_stable(&mut self) -> Result<Weighing, MtSicsError> {
        let reply = self.request("S", &["S"], self.config.stable_timeout).await?;
        weighing("S", reply)
    }

    /// `SI`: the weight now, stable or not.
    pub async fn weight_now(&mut self) -> Result<Weighing, MtSicsError> {
        let reply = self.request("SI", &["S", "SI"], self.config.reply_timeout).await?;
        weighing("SI", reply)
    }

    /// `T`: tares once stable; returns the tare weight in grams.
    pub async fn tare(&mut self) -> Result<f64, MtSicsError> {
        let reply = self.request("T", &["T"], self.config.stable_timeout).await?;
        tare_grams("T", reply).map(|(grams, _)| grams)
    }

    /// `TI`: tares now; returns the tare in grams and whether it was taken stable.
    pub async fn tare_now(&mut self) -> Result<(f64, bool), MtSicsError> {
        let reply = self.request("TI", &["TI", "T"], self.config.reply_timeout).await?;
        tare_grams("TI", reply)
    }

    /// `Z`: zeroes once stable.
    pub async fn zero(&mut self) -> Result<(), MtSicsError> {
        let reply = self.request("Z", &["Z"], self.config.stable_timeout).await?;
        done_status("Z", reply).map(|_| ())
    }

    /// `ZI`: zeroes now; returns [`Status::Stable`], [`Status::Dynamic`], or
    /// [`Status::Done`] where the balance does not say which.
    pub async fn zero_now(&mut self) -> Result<Status, MtSicsError> {
        let reply = self.request("ZI", &["ZI", "Z"], self.config.reply_timeout).await?;
        done_status("ZI", reply)
    }

    /// `@`: resets the balance (aborting any pending command or stream); returns its serial
    /// number.
    pub async fn reset(&mut self) -> Result<String, MtSicsError> {
        self.streaming = false;
        self.needs_resync = false;
        let reply = self.exchange("@", &["I4", "@"], self.config.reply_timeout).await?;
        text("@", reply)
    }

    /// `I2`: balance data (model, capacity, unit).
    pub async fn balance_data(&mut self) -> Result<String, MtSicsError> {
        let reply = self.request("I2", &["I2", "I1"], self.config.reply_timeout).await?;
        text("I2", reply)
    }

    /// `I4`: the serial number.
    pub async fn serial_number(&mut self) -> Result<String, MtSicsError> {
        let reply = self.request("I4", &["I4"], self.config.reply_timeout).await?;
        text("I4", reply)
    }

    /// `SIR`: starts a stream of weights; read it with [`Self::next_streamed`] or
    /// [`Self::latest_streamed`], stop it with [`Self::stop_streaming`] (any other command
    /// stops it first, too).
    pub async fn start_streaming(&mut self) -> Result<(), MtSicsError> {
        if self.streaming {
            return Ok(());
        }
        self.prepare("SIR").await?;
        self.send("SIR").await?;
        self.streaming = true;
        Ok(())
    }

    /// The next weight of the stream.
    pub async fn next_streamed(&mut self) -> Result<Weighing, MtSicsError> {
        if !self.streaming {
            return Err(MtSicsError::Unexpected {
                command: "SIR".into(),
                line: "(no stream running)".into(),
            });
        }
        let deadline = Instant::now() + self.config.reply_timeout;
        let reply = match self.await_reply("SIR", &["S", "SI", "SIR"], deadline).await {
            Ok(reply) => reply,
            Err(error) => {
                // A garbled line leaves the stream running; anything else ends it here, and
                // the balance may still be streaming, so the next command resets first.
                if !matches!(error, MtSicsError::Malformed { .. } | MtSicsError::BadByte { .. }) {
                    self.streaming = false;
                    self.needs_resync = !matches!(error, MtSicsError::Disconnected { .. });
                }
                return Err(error);
            }
        };
        weighing("SIR", reply)
    }

    /// The newest weight of the stream: lines that have already arrived are read and all but
    /// the last dropped, so a slow caller does not fall behind the balance. Waits for the
    /// next line when none is there.
    pub async fn latest_streamed(&mut self) -> Result<Weighing, MtSicsError> {
        let mut latest = self.next_streamed().await?;
        loop {
            match self.decoder.next_line() {
                Ok(Some(line)) => {
                    if let Ok(reply @ Reply::Response { .. }) = parse_reply(&line) {
                        if let Ok(w) = weighing("SIR", reply) {
                            latest = w;
                        }
                    }
                    continue;
                }
                Ok(None) => {}
                Err(_) => continue,
            }
            // A zero timeout polls the read once: it takes what is there without waiting.
            let mut buf = [0u8; 1024];
            match tokio::time::timeout(Duration::ZERO, self.io.read(&mut buf)).await {
                Ok(Ok(n)) if n > 0 => self.decoder.push(&buf[..n]),
                // Nothing ready now, or a closed link that the next read will report.
                _ => return Ok(latest),
            }
        }
    }

    /// Stops an `SIR` stream with `@`, dropping the weights still in flight.
    pub async fn stop_streaming(&mut self) -> Result<(), MtSicsError> {
        if !self.streaming {
            return Ok(());
        }
        self.reset().await.map(|_| ())
    }

    /// Sends `command` and waits for the first reply whose identifier is in `ids`.
    async fn request(
        &mut self,
        command: &str,
        ids: &[&str],
        timeout: Duration,
    ) -> Result<Reply, MtSicsError> {
        self.prepare(command).await?;
        self.exchange(command, ids, timeout).await
    }

    /// Sends `command` as the link stands and waits for its reply.
    async fn exchange(
        &mut self,
        command: &str,
        ids: &[&str],
        timeout: Duration,
    ) -> Result<Reply, MtSicsError> {
        // A caller that drops this future (its own deadline) leaves the reply in flight:
        // until the reply is read, the next command must resynchronise first.
        self.needs_resync = true;
        self.send(command).await?;
        let result = self.await_reply(command, ids, Instant::now() + timeout).await;
        self.needs_resync = matches!(result, Err(MtSicsError::Timeout { .. }));
        result
    }

    /// Brings the link to a state where `command` can be sent: no stream, no late reply.
    async fn prepare(&mut self, command: &str) -> Result<(), MtSicsError> {
        if command == "@" {
            return Ok(());
        }
        if self.streaming || self.needs_resync {
            self.streaming = false;
            self.needs_resync = false;
            self.exchange("@", &["I4", "@"], self.config.reply_timeout).await?;
        }
        Ok(())
    }

    async fn send(&mut self, command: &str) -> Result<(), MtSicsError> {
        let bytes = encode_command(command);
        let written = self.io.write_all(&bytes).await;
        let flushed = match written {
            Ok(()) => self.io.flush().await,
            Err(e) => Err(e),
        };
        flushed.map_err(|e| link_error(&format!("sending {command}"), &e))
    }

    async fn await_reply(
        &mut self,
        command: &str,
        ids: &[&str],
        deadline: Instant,
    ) -> Result<Reply, MtSicsError> {
        for _ in 0..MAX_STRAY_LINES {
            let line = self.read_line(command, deadline).await?;
            let reply = parse_reply(&line)?;
            match &reply {
                Reply::Error(kind) => return Err(line_error(command, *kind)),
                Reply::Response { id, .. } if ids.contains(&id.as_str()) => return Ok(reply),
                Reply::Response { .. } => {
                    tracing::debug!(command, line, "skipping MT-SICS line that answers nothing");
                }
            }
        }
        Err(MtSicsError::Unexpected {
            command: command.into(),
            line: format!("{MAX_STRAY_LINES} lines, none a reply"),
        })
    }

    async fn read_line(&mut self, command: &str, deadline: Instant) -> Result<String, MtSicsError> {
        loop {
            if let Some(line) = self.decoder.next_line()? {
                return Ok(line);
            }
            let mut buf = [0u8; 1024];
            let n = match tokio::time::timeout_at(deadline, self.io.read(&mut buf)).await {
                Err(_) => {
                    return Err(MtSicsError::Timeout {
                        command: command.into(),
                        timeout_ms: self.timeout_ms_for(command),
                    });
                }
                Ok(Err(e)) => return Err(link_error(&format!("awaiting reply to {command}"), &e)),
                Ok(Ok(0)) => {
                    return Err(MtSicsError::Disconnected {
                        context: format!("awaiting reply to {command}"),
                    })
                }
                Ok(Ok(n)) => n,
            };
            self.decoder.push(&buf[..n]);
        }
    }

    fn timeout_ms_for(&self, command: &str) -> u64 {
        let timeout = match command {
            "S" | "T" | "Z" => self.config.stable_timeout,
            _ => self.config.reply_timeout,
        };
        u64::try_from(timeout.as_millis()).unwrap_or(u64::MAX)
    }
}

fn link_error(context: &str, error: &std::io::Error) -> MtSicsError {
    use std::io::ErrorKind::*;
    match error.kind() {
        BrokenPipe | ConnectionReset | ConnectionAborted | UnexpectedEof | NotConnected => {
            MtSicsError::Disconnected { context: format!("{context}: {error}") }
        }
        _ => MtSicsError::io(context, error),
    }
}

fn line_error(command: &str, kind: LineError) -> MtSicsError {
    let command = command.to_string();
    match kind {
        LineError::Syntax => MtSicsError::Syntax { command },
        LineError::Transmission => MtSicsError::Transmission { command },
        LineError::Logical => MtSicsError::Logical { command },
    }
}

/// The refusal a status stands for, on a command that has no weight to give.
fn refusal(command: &str, status: Status) -> Option<MtSicsError> {
    let command = command.to_string();
    match status {
        Status::Busy => Some(MtSicsError::Busy { command }),
        Status::BadParameter => Some(MtSicsError::BadParameter { command }),
        Status::Overload => Some(MtSicsError::Overload { command }),
        Status::Underload => Some(MtSicsError::Underload { command }),
        _ => None,
    }
}

fn unexpected(command: &str, id: &str, status: Status, body: &Body) -> MtSicsError {
    MtSicsError::Unexpected {
        command: command.into(),
        line: format!("{id} {} {body:?}", status.letter()),
    }
}

fn grams_of(
    command: &str,
    id: &str,
    status: Status,
    value: f64,
    unit: &str,
) -> Result<f64, MtSicsError> {
    to_grams(value, unit).ok_or_else(|| MtSicsError::UnknownUnit {
        unit: unit.into(),
        line: format!("{id} {} {value} {unit} (reply to {command})", status.letter()),
    })
}

fn weighing(command: &str, reply: Reply) -> Result<Weighing, MtSicsError> {
    let Reply::Response { id, status, body } = reply else {
        return Err(MtSicsError::Unexpected { command: command.into(), line: "line error".into() });
    };
    match (status, &body) {
        (Status::Stable, Body::Weight { value, unit }) => {
            Ok(Weighing::Stable { grams: grams_of(command, &id, status, *value, unit)? })
        }
        (Status::Dynamic, Body::Weight { value, unit }) => {
            Ok(Weighing::Dynamic { grams: grams_of(command, &id, status, *value, unit)? })
        }
        // Some balances add the last weight after the sign; the state is what counts.
        (Status::Overload, _) => Ok(Weighing::Overload),
        (Status::Underload, _) => Ok(Weighing::Underload),
        (Status::Stable | Status::Dynamic, _) => Err(MtSicsError::Malformed {
            line: format!("{id} {} {body:?}", status.letter()),
            reason: format!("reply to {command} has no weight"),
        }),
        _ => {
            Err(refusal(command, status).unwrap_or_else(|| unexpected(command, &id, status, &body)))
        }
    }
}

fn tare_grams(command: &str, reply: Reply) -> Result<(f64, bool), MtSicsError> {
    match weighing(command, reply)? {
        Weighing::Stable { grams } => Ok((grams, true)),
        Weighing::Dynamic { grams } => Ok((grams, false)),
        Weighing::Overload => Err(MtSicsError::Overload { command: command.into() }),
        Weighing::Underload => Err(MtSicsError::Underload { command: command.into() }),
    }
}

fn done_status(command: &str, reply: Reply) -> Result<Status, MtSicsError> {
    let Reply::Response { id, status, body } = reply else {
        return Err(MtSicsError::Unexpected { command: command.into(), line: "line error".into() });
    };
    match status {
        Status::Done | Status::Stable | Status::Dynamic => Ok(status),
        _ => {
            Err(refusal(command, status).unwrap_or_else(|| unexpected(command, &id, status, &body)))
        }
    }
}

fn text(command: &str, reply: Reply) -> Result<String, MtSicsError> {
    let Reply::Response { id, status, body } = reply else {
        return Err(MtSicsError::Unexpected { command: command.into(), line: "line error".into() });
    };
    if let Some(error) = refusal(command, status) {
        return Err(error);
    }
    match (status, body) {
        (Status::Done, Body::Text(fields)) => Ok(fields.join(" ")),
        (Status::Done, Body::Weight { value, unit }) => Ok(format!("{value} {unit}")),
        (status, body) => Err(unexpected(command, &id, status, &body)),
    }
}
