//! The simulated balance's MT-SICS server: spec-conformant replies from a
//! [`BalanceBackend`], over any byte stream, paced in real time.
//!
//! It answers as real balances do, not as emulators do: `SI` is answered `S S|D ...`;
//! `S`, `T` and `Z` wait for stability (up to [`ServerConfig::stable_timeout`], then `I`);
//! `ZI` answers `ZI S` or `ZI D`; `@` aborts what is pending and queued, clears the tare and
//! answers `I4 A "<serial>"`; commands are upper case and anything else is `ES`; a
//! parameter where none belongs is `<cmd> L`; bytes outside ASCII give `ET`.
//!
//! [`SharedBalance`] holds the backend and the pan load behind a mutex, so several clients,
//! the physics ticker ([`run_physics`]) and the load feeds ([`super::feed`]) share one
//! balance. Pure parts ([`respond`]) turn a command line into an [`Action`] and are tested
//! without I/O; [`serve_connection`] adds the waiting for stability and the `SIR` stream.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::TcpListener;
use tokio::time::Instant;

use super::backend::{BackendReading, BalanceBackend, ZeroRefused};
use super::codec::LineDecoder;
use super::error::MtSicsError;
use quama_station::clock::StationClock;
use quama_station::scale::WeightStatus;

/// Timing of the server.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServerConfig {
    /// How long `S`, `T`, `Z` wait for stability before answering `I`.
    pub stable_timeout: Duration,
    /// Interval of `SIR` lines.
    pub stream_interval: Duration,
    /// How often a pending `S`, `T`, `Z` looks at the balance again.
    pub poll_interval: Duration,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            stable_timeout: Duration::from_secs(5),
            stream_interval: Duration::from_millis(100),
            poll_interval: Duration::from_millis(10),
        }
    }
}

struct BalanceState {
    backend: Box<dyn BalanceBackend>,
    pan_load_g: f64,
    /// Time stamp of the newest feed line applied, seconds of the feed's clock.
    feed_time_s: Option<f64>,
    /// Injected faults (`sim-balance --inject`), and the first load the feed gave (what
    /// `5g` counts from).
    faults: Vec<InjectedFault>,
    first_load_g: Option<f64>,
}

/// A fault injected into the served balance, and the reading when it struck.
struct InjectedFault {
    injector: quama_sim::Injector,
    at_fire: Option<BackendReading>,
}

impl BalanceState {
    /// The backend's reading through the faults that have struck.
    fn faulted_reading(&self) -> BackendReading {
        let healthy = self.backend.reading();
        let now_s = self.feed_time_s.unwrap_or(0.0);
        let as_scale = |r: BackendReading| quama_station::ScaleReading {
            time_s: now_s,
            grams: r.net_g,
            status: r.status,
        };
        let mut out = as_scale(healthy);
        for fault in &self.faults {
            let (Some(t0), Some(at_fire)) = (fault.injector.fired_at_s(), fault.at_fire) else {
                continue;
            };
            out = fault.injector.spec.kind.apply_to_reading(out, as_scale(at_fire), now_s - t0);
        }
        BackendReading { net_g: out.grams, status: out.status }
    }

    /// The wire fault that has struck, if any (a `dropout` is silence on the wire).
    fn wire_fault(&self) -> Option<quama_sim::FaultKind> {
        use quama_sim::FaultKind;
        self.faults.iter().filter(|f| f.injector.fired_at_s().is_some()).find_map(|f| {
            match f.injector.spec.kind {
                FaultKind::Dropout => Some(FaultKind::Silence),
                k if k.is_wire_only() => Some(k),
                _ => None,
            }
        })
    }
}

/// One balance shared by its clients, its physics and its load feeds.
#[derive(Clone)]
pub struct SharedBalance {
    state: Arc<Mutex<BalanceState>>,
}

impl std::fmt::Debug for SharedBalance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SharedBalance").field("pan_load_g", &self.pan_load_g()).finish()
    }
}

impl SharedBalance {
    pub fn new(backend: Box<dyn BalanceBackend>) -> Self {
        let state = BalanceState {
            backend,
            pan_load_g: 0.0,
            feed_time_s: None,
            faults: Vec::new(),
            first_load_g: None,
        };
        SharedBalance { state: Arc::new(Mutex::new(state)) }
    }

    fn lock(&self) -> MutexGuard<'_, BalanceState> {
        // A panic while holding the lock leaves plain numbers behind: still usable.
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    pub fn set_pan_load_g(&self, load_g: f64) {
        if load_g.is_finite() {
            self.lock().pan_load_g = load_g;
        }
    }

    /// Applies a feed line: the load from `time_s` on; lines older than the newest applied
    /// are dropped, so a feed that reconnects and replays cannot move the load back.
    /// Returns whether it was applied.
    pub fn apply_feed(&self, time_s: f64, load_g: f64) -> bool {
        let mut state = self.lock();
        if state.feed_time_s.is_some_and(|t| time_s < t) || !load_g.is_finite() {
            return false;
        }
        state.feed_time_s = Some(time_s);
        state.pan_load_g = load_g;
        true
    }

    pub fn pan_load_g(&self) -> f64 {
        self.lock().pan_load_g
    }

    /// Injects a fault (`sim-balance --inject`); its trigger follows the load feed, whose
    /// lines then carry the arm's tilt (`<time_s> <pan_load_g> <tilt_deg> <target_deg>`).
    pub fn inject(&self, spec: quama_sim::FaultSpec) {
        self.lock()
            .faults
            .push(InjectedFault { injector: quama_sim::Injector::new(spec), at_fire: None });
    }

    /// Updates the fault triggers with what the feed says the arm does.
    pub fn observe_arm(&self, time_s: f64, tilt_deg: f64, target_tilt_deg: f64) {
        let mut state = self.lock();
        let load_g = state.pan_load_g;
        let first = *state.first_load_g.get_or_insert(load_g);
        let view =
            quama_sim::WorldView { time_s, tilt_deg, target_tilt_deg, landed_g: load_g - first };
        let reading = state.backend.reading();
        for fault in state.faults.iter_mut() {
            let before = fault.injector.fired_at_s();
            if fault.injector.update(&view).is_some() && before.is_none() {
                tracing::warn!(fault = %fault.injector.spec, time_s, "injected fault strikes");
                fault.at_fire = Some(reading);
            }
        }
    }

    /// The wire fault that has struck (`drop`, `garbage`, `silence`), if any.
    pub fn wire_fault(&self) -> Option<quama_sim::FaultKind> {
        self.lock().wire_fault()
    }

    pub fn reading(&self) -> BackendReading {
        self.lock().faulted_reading()
    }

    /// Advances the physics by `dt_s` under the present pan load.
    pub fn step(&self, dt_s: f64) {
        let mut state = self.lock();
        let load_g = state.pan_load_g;
        state.backend.step(dt_s, load_g);
    }

    fn with_backend<R>(&self, f: impl FnOnce(&mut dyn BalanceBackend) -> R) -> R {
        f(self.lock().backend.as_mut())
    }
}

/// Steps the balance in real time every `tick`, forever (or until the clock fails).
pub async fn run_physics<C: StationClock>(balance: SharedBalance, mut clock: C, tick: Duration) {
    let tick_s = tick.as_secs_f64().max(1e-4);
    let mut last_s = clock.now_s();
    loop {
        if clock.sleep_until(last_s + tick_s).await.is_err() {
            return;
        }
        let now_s = clock.now_s();
        balance.step(now_s - last_s);
        last_s = now_s;
    }
}

/// A command that waits for stability.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StableCommand {
    Weigh,
    Tare,
    Zero,
}

/// What the server does with a command line.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Send these lines (without terminators).
    Reply(Vec<String>),
    /// Wait for stability, then answer.
    AwaitStable(StableCommand),
    /// Start an `SIR` stream.
    Stream,
    /// `@`: abort pending and queued commands, then send this line.
    Reset(String),
}

fn single(line: String) -> Action {
    Action::Reply(vec![line])
}

/// Decimal places that show the resolution (0.01 g: 2).
fn decimals(resolution_g: f64) -> usize {
    if resolution_g >= 1.0 || resolution_g.is_nan() || resolution_g <= 0.0 {
        return 0;
    }
    (-resolution_g.log10()).ceil().clamp(0.0, 6.0) as usize
}

/// `<id> <status> <value right-aligned in 10> g`.
pub fn weight_line(id: &str, status: char, grams: f64, resolution_g: f64) -> String {
    let value = format!("{:.*}", decimals(resolution_g), grams);
    format!("{id} {status} {value:>10} g")
}

/// `S S|D ...`, `S +` or `S -` for a reading.
fn immediate_weight(reading: BackendReading, resolution_g: f64) -> String {
    match reading.status {
        WeightStatus::Overload => "S +".into(),
        WeightStatus::Underload => "S -".into(),
        WeightStatus::Stable => weight_line("S", 'S', reading.net_g, resolution_g),
        WeightStatus::Dynamic => weight_line("S", 'D', reading.net_g, resolution_g),
    }
}

/// The commands `I0` lists, with their MT-SICS level.
const COMMANDS: &[(u8, &str)] = &[
    (0, "I0"),
    (0, "I1"),
    (0, "I2"),
    (0, "I3"),
    (0, "I4"),
    (0, "I5"),
    (0, "S"),
    (0, "SI"),
    (0, "SIR"),
    (0, "Z"),
    (0, "ZI"),
    (0, "@"),
    (1, "T"),
    (1, "TI"),
    (1, "TA"),
    (1, "TAC"),
    (1, "D"),
    (1, "DW"),
];

/// Turns one command line into an [`Action`]; commands that need no waiting act on the
/// balance here.
pub fn respond(line: &str, balance: &SharedBalance) -> Action {
    let line = line.trim();
    let (name, args) = match line.find(' ') {
        Some(i) => (&line[..i], line[i..].trim()),
        None => (line, ""),
    };
    let takes_args = name == "D";
    if !COMMANDS.iter().any(|(_, c)| *c == name) {
        return single("ES".into());
    }
    if !args.is_empty() && !takes_args {
        return single(format!("{name} L"));
    }
    let reading = balance.reading();
    balance.with_backend(|backend| {
        let identity = backend.identity();
        let res = identity.resolution_g;
        match name {
            "S" => Action::AwaitStable(StableCommand::Weigh),
            "T" => Action::AwaitStable(StableCommand::Tare),
            "Z" => Action::AwaitStable(StableCommand::Zero),
            "SIR" => Action::Stream,
            "SI" => single(immediate_weight(reading, res)),
            "TI" => single(match reading.status {
                WeightStatus::Overload => "TI +".into(),
                WeightStatus::Underload => "TI -".into(),
                status => {
                    let letter = if status == WeightStatus::Stable { 'S' } else { 'D' };
                    weight_line("TI", letter, backend.tare(), res)
                }
            }),
            "TA" => single(weight_line("TA", 'A', backend.tare_g(), res)),
            "TAC" => {
                backend.clear_tare();
                single("TAC A".into())
            }
            "ZI" => single(match (reading.status, backend.zero()) {
                (_, Err(ZeroRefused::AboveRange)) => "ZI +".into(),
                (_, Err(ZeroRefused::BelowRange)) => "ZI -".into(),
                (WeightStatus::Stable, Ok(())) => "ZI S".into(),
                (_, Ok(())) => "ZI D".into(),
            }),
            "@" => {
                backend.clear_tare();
                Action::Reset(format!("I4 A \"{}\"", identity.serial_number))
            }
            "I0" => Action::Reply(
                COMMANDS
                    .iter()
                    .enumerate()
                    .map(|(i, (level, c))| {
                        let more = if i + 1 == COMMANDS.len() { 'A' } else { 'B' };
                        format!("I0 {more} {level} \"{c}\"")
                    })
                    .collect(),
            ),
            "I1" => single("I1 A \"01\" \"2.30\" \"2.20\" \"1.00\" \"1.00\"".into()),
            "I2" => single(format!(
                "I2 A \"{} {:.*} g\"",
                identity.model,
                decimals(res),
                identity.capacity_g
            )),
            "I3" => single("I3 A \"1.0.0 quama-dose\"".into()),
            "I4" => single(format!("I4 A \"{}\"", identity.serial_number)),
            "I5" => single("I5 A \"QD-0001\"".into()),
            "D" => single("D A".into()),
            "DW" => single("DW A".into()),
            _ => single("ES".into()),
        }
    })
}

/// The answer to a pending stable command if it can be given now.
fn settle(command: StableCommand, balance: &SharedBalance, timed_out: bool) -> Option<String> {
    let reading = balance.reading();
    balance.with_backend(|backend| {
        let res = backend.identity().resolution_g;
        let id = match command {
            StableCommand::Weigh => "S",
            StableCommand::Tare => "T",
            StableCommand::Zero => "Z",
        };
        match reading.status {
            WeightStatus::Overload => return Some(format!("{id} +")),
            WeightStatus::Underload => return Some(format!("{id} -")),
            WeightStatus::Dynamic if timed_out => return Some(format!("{id} I")),
            WeightStatus::Dynamic => return None,
            WeightStatus::Stable => {}
        }
        Some(match command {
            StableCommand::Weigh => weight_line("S", 'S', reading.net_g, res),
            StableCommand::Tare => weight_line("T", 'S', backend.tare(), res),
            StableCommand::Zero => match backend.zero() {
                Ok(()) => "Z A".into(),
                Err(ZeroRefused::AboveRange) => "Z +".into(),
                Err(ZeroRefused::BelowRange) => "Z -".into(),
            },
        })
    })
}

/// A received line waiting its turn.
enum Queued {
    Line(String),
    TooLong,
    BadByte,
}

enum Pending {
    Stable { command: StableCommand, deadline: Instant },
    Stream { next: Instant },
}

/// Serves one client (a TCP connection or a serial line) until it closes.
pub async fn serve_connection<T>(
    io: T,
    balance: SharedBalance,
    config: ServerConfig,
) -> Result<(), MtSicsError>
where
    T: AsyncRead + AsyncWrite + Unpin,
{
    let (mut reader, mut writer) = tokio::io::split(io);
    let mut decoder = LineDecoder::new();
    let mut queue: VecDeque<Queued> = VecDeque::new();
    let mut pending: Option<Pending> = None;
    let mut buf = [0u8; 1024];
    loop {
        match balance.wire_fault() {
            Some(quama_sim::FaultKind::Drop) => return Ok(()),
            Some(quama_sim::FaultKind::Silence) => {
                queue.clear();
                pending = None;
            }
            Some(quama_sim::FaultKind::Garbage) if !queue.is_empty() || pending.is_some() => {
                queue.clear();
                pending = None;
                let garbage = b"\xff\xfe\x00#!garbage\x07\r\n";
                writer.write_all(garbage).await.map_err(|e| MtSicsError::io("writing", &e))?;
            }
            _ => {}
        }
        while pending.is_none() {
            let Some(queued) = queue.pop_front() else { break };
            pending = execute(&queued, &balance, &config, &mut writer).await?;
        }
        let wake = match &pending {
            Some(Pending::Stable { .. }) => Some(Instant::now() + config.poll_interval),
            Some(Pending::Stream { next }) => Some(*next),
            None => None,
        };
        tokio::select! {
            read = reader.read(&mut buf) => {
                let n = read.map_err(|e| MtSicsError::io("reading a command", &e))?;
                if n == 0 {
                    return Ok(());
                }
                decoder.push(&buf[..n]);
                loop {
                    match decoder.next_line() {
                        Ok(Some(line)) => {
                            if line.trim() == "@" {
                                queue.clear();
                                pending = None;
                            } else if matches!(pending, Some(Pending::Stream { .. })) {
                                // Any command ends a stream.
                                pending = None;
                            }
                            queue.push_back(Queued::Line(line));
                        }
                        Ok(None) => break,
                        Err(MtSicsError::LineTooLong { .. }) => queue.push_back(Queued::TooLong),
                        Err(_) => queue.push_back(Queued::BadByte),
                    }
                }
            }
            _ = sleep_until_opt(wake) => {
                pending = match pending.take() {
                    Some(Pending::Stable { command, deadline }) => {
                        match settle(command, &balance, Instant::now() >= deadline) {
                            Some(line) => {
                                write_lines(&mut writer, &[line]).await?;
                                None
                            }
                            None => Some(Pending::Stable { command, deadline }),
                        }
                    }
                    Some(Pending::Stream { next }) => {
                        let line = immediate_weight(balance.reading(), resolution(&balance));
                        write_lines(&mut writer, &[line]).await?;
                        // After a stall (a loaded machine) go on from now rather than burst.
                        Some(Pending::Stream { next: (next + config.stream_interval).max(Instant::now()) })
                    }
                    None => None,
                };
            }
        }
    }
}

fn resolution(balance: &SharedBalance) -> f64 {
    balance.with_backend(|b| b.identity().resolution_g)
}

async fn sleep_until_opt(wake: Option<Instant>) {
    match wake {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

/// Runs one queued line; returns what is left pending.
async fn execute<W: AsyncWrite + Unpin>(
    queued: &Queued,
    balance: &SharedBalance,
    config: &ServerConfig,
    writer: &mut W,
) -> Result<Option<Pending>, MtSicsError> {
    let action = match queued {
        Queued::TooLong => single("ES".into()),
        Queued::BadByte => single("ET".into()),
        Queued::Line(line) => respond(line, balance),
    };
    match action {
        Action::Reply(lines) => {
            write_lines(writer, &lines).await?;
            Ok(None)
        }
        Action::Reset(line) => {
            write_lines(writer, &[line]).await?;
            Ok(None)
        }
        Action::AwaitStable(command) => match settle(command, balance, false) {
            Some(line) => {
                write_lines(writer, &[line]).await?;
                Ok(None)
            }
            None => Ok(Some(Pending::Stable {
                command,
                deadline: Instant::now() + config.stable_timeout,
            })),
        },
        Action::Stream => Ok(Some(Pending::Stream { next: Instant::now() })),
    }
}

async fn write_lines<W: AsyncWrite + Unpin>(
    writer: &mut W,
    lines: &[String],
) -> Result<(), MtSicsError> {
    let mut bytes = Vec::new();
    for line in lines {
        bytes.extend_from_slice(line.as_bytes());
        bytes.extend_from_slice(b"\r\n");
    }
    writer.write_all(&bytes).await.map_err(|e| MtSicsError::io("writing a reply", &e))?;
    writer.flush().await.map_err(|e| MtSicsError::io("writing a reply", &e))
}

/// Accepts TCP clients forever, each served on its own task.
pub async fn serve_tcp(
    listener: TcpListener,
    balance: SharedBalance,
    config: ServerConfig,
) -> Result<(), MtSicsError> {
    loop {
        let (stream, peer) =
            listener.accept().await.map_err(|e| MtSicsError::io("accepting a client", &e))?;
        let balance = balance.clone();
        tokio::spawn(async move {
            if let Err(error) = serve_connection(stream, balance, config).await {
                tracing::info!(%peer, %error, "MT-SICS client ended");
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mtsics::backend::{LagBalance, LagBalanceConfig};
    use tokio::io::{AsyncBufReadExt, BufReader};

    fn settled(load_g: f64) -> SharedBalance {
        let balance = SharedBalance::new(Box::new(LagBalance::new(LagBalanceConfig::default())));
        balance.set_pan_load_g(load_g);
        for _ in 0..300 {
            balance.step(0.01);
        }
        balance
    }

    fn reply(line: &str, balance: &SharedBalance) -> Vec<String> {
        match respond(line, balance) {
            Action::Reply(lines) => lines,
            other => panic!("{line}: {other:?}"),
        }
    }

    #[test]
    fn formats_weights_right_aligned_with_the_resolution() {
        assert_eq!(weight_line("S", 'S', 12.5, 0.01), "S S      12.50 g");
        assert_eq!(weight_line("S", 'D', -0.001, 0.001), "S D     -0.001 g");
        assert_eq!(weight_line("T", 'S', 100.0, 0.1), "T S      100.0 g");
    }

    #[test]
    fn answers_immediate_commands_as_real_balances_do() {
        let balance = settled(12.5);
        assert_eq!(reply("SI", &balance), ["S S      12.50 g"]);
        assert_eq!(reply("TI", &balance), ["TI S      12.50 g"]);
        assert_eq!(reply("SI", &balance), ["S S       0.00 g"]);
        assert_eq!(reply("TA", &balance), ["TA A      12.50 g"]);
        assert_eq!(reply("TAC", &balance), ["TAC A"]);
        assert_eq!(reply("SI", &balance), ["S S      12.50 g"]);
        assert_eq!(reply("ZI", &balance), ["ZI +"], "12.5 g is outside the 2 % zero range");
        assert_eq!(reply("I4", &balance), ["I4 A \"QD00000001\""]);
        assert_eq!(reply("I2", &balance), ["I2 A \"QD-SIM220 Simulated 220.00 g\""]);
        assert_eq!(reply("si", &balance), ["ES"]);
        assert_eq!(reply("XYZ", &balance), ["ES"]);
        assert_eq!(reply("SI 5", &balance), ["SI L"]);
        let listing = reply("I0", &balance);
        assert_eq!(listing.first().map(String::as_str), Some("I0 B 0 \"I0\""));
        assert!(listing.last().is_some_and(|l| l.starts_with("I0 A")));
    }

    #[test]
    fn zero_now_says_whether_it_was_stable() {
        let balance = settled(1.0);
        assert_eq!(reply("ZI", &balance), ["ZI S"]);
        assert_eq!(reply("SI", &balance), ["S S       0.00 g"]);
        balance.set_pan_load_g(2.0);
        balance.step(0.05);
        assert_eq!(reply("ZI", &balance), ["ZI D"]);
    }

    #[test]
    fn reset_clears_the_tare_and_reports_the_serial_number() {
        let balance = settled(20.0);
        reply("TI", &balance);
        assert_eq!(respond("@", &balance), Action::Reset("I4 A \"QD00000001\"".into()));
        assert_eq!(reply("SI", &balance), ["S S      20.00 g"]);
    }

    #[test]
    fn flags_overload_and_underload() {
        let balance = settled(500.0);
        assert_eq!(reply("SI", &balance), ["S +"]);
        assert_eq!(reply("TI", &balance), ["TI +"]);
        assert_eq!(settle(StableCommand::Weigh, &balance, false).as_deref(), Some("S +"));
        let balance = settled(-50.0);
        assert_eq!(reply("SI", &balance), ["S -"]);
        assert_eq!(settle(StableCommand::Zero, &balance, false).as_deref(), Some("Z -"));
    }

    async fn next_line<R: tokio::io::AsyncBufRead + Unpin>(reader: &mut R) -> String {
        let mut line = String::new();
        reader.read_line(&mut line).await.unwrap();
        line
    }

    /// A balance whose physics runs on tokio's (paused) clock, served over a duplex.
    fn served(config: ServerConfig) -> (SharedBalance, tokio::io::DuplexStream) {
        let balance = settled(0.0);
        let (client, server) = tokio::io::duplex(4096);
        tokio::spawn(run_physics(
            balance.clone(),
            quama_station::WallClock::new(),
            Duration::from_millis(10),
        ));
        let served = balance.clone();
        tokio::spawn(async move { serve_connection(server, served, config).await });
        (balance, client)
    }

    #[tokio::test(start_paused = true)]
    async fn stable_weight_waits_for_stability_and_queues_what_follows() {
        let (balance, client) = served(ServerConfig::default());
        let (read, mut write) = tokio::io::split(client);
        let mut reader = BufReader::new(read);
        balance.set_pan_load_g(30.0);
        tokio::time::sleep(Duration::from_millis(30)).await;
        assert!(!balance.reading().status.eq(&WeightStatus::Stable));
        write.write_all(b"S\r\nSI\r\n").await.unwrap();
        assert_eq!(next_line(&mut reader).await, "S S      30.00 g\r\n");
        assert_eq!(next_line(&mut reader).await, "S S      30.00 g\r\n");
    }

    #[tokio::test(start_paused = true)]
    async fn stable_commands_give_up_with_i_and_reset_aborts_them() {
        let config =
            ServerConfig { stable_timeout: Duration::from_millis(50), ..ServerConfig::default() };
        let (balance, client) = served(config);
        let (read, mut write) = tokio::io::split(client);
        let mut reader = BufReader::new(read);
        balance.set_pan_load_g(100.0);
        tokio::time::sleep(Duration::from_millis(30)).await;
        write.write_all(b"T\r\n").await.unwrap();
        assert_eq!(next_line(&mut reader).await, "T I\r\n");
        balance.set_pan_load_g(0.0);
        tokio::time::sleep(Duration::from_millis(30)).await;
        write.write_all(b"Z\r\n").await.unwrap();
        tokio::time::sleep(Duration::from_millis(10)).await;
        write.write_all(b"SI\r\n@\r\n").await.unwrap();
        // Z was pending (the load is still moving) and SI queued: @ drops both.
        assert_eq!(next_line(&mut reader).await, "I4 A \"QD00000001\"\r\n");
    }

    #[tokio::test(start_paused = true)]
    async fn streams_until_reset_and_answers_bad_bytes_with_et() {
        let (balance, client) = served(ServerConfig::default());
        let (read, mut write) = tokio::io::split(client);
        let mut reader = BufReader::new(read);
        balance.set_pan_load_g(5.0);
        write.write_all(b"SIR\r\n").await.unwrap();
        let mut lines = Vec::new();
        for _ in 0..40 {
            lines.push(next_line(&mut reader).await);
        }
        assert!(lines.iter().all(|l| l.starts_with("S S ") || l.starts_with("S D ")), "{lines:?}");
        assert_eq!(lines.last().map(String::as_str), Some("S S       5.00 g\r\n"));
        write.write_all(b"@\r\n").await.unwrap();
        loop {
            let line = next_line(&mut reader).await;
            if line.starts_with("I4") {
                break;
            }
            assert!(line.starts_with("S "), "{line:?}");
        }
        write.write_all(b"S\xfe\r\n").await.unwrap();
        assert_eq!(next_line(&mut reader).await, "ET\r\n");
    }
}
