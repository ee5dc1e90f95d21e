//! [`SimXArmServer`]: the simulated controller ([`SimController`]) on sockets, paced in
//! real time, for peers that expect a live xArm (the vendor SDK, the `sim-xarm` subcommand,
//! end-to-end tests).
//!
//! The command channel and the three report streams listen on TCP addresses of the caller's
//! choice and, optionally, on the Unix sockets the vendor SDK tries before TCP
//! (`<dir>/xarmcontroller_uds_<port>`, `<dir>` = `/tmp` for the SDK): 502 for commands,
//! 30001 normal, 30002 rich, 30003 real. A ticker advances the arm every few milliseconds
//! and routes motion feedback pushes to the connection that asked for the motion. The
//! server is the only part that reads a clock; it passes the time to the controller.
//!
//! Every connection is served on its own task; a malformed frame, a stalled reader or a
//! closed socket ends that connection only (logged), never the server. [`pose_watch`]
//! gives the arm's pose stream to whoever runs beside it (the pouring simulator or a
//! sibling process via the `real` report stream at 100 Hz).
//!
//! [`pose_watch`]: SimXArmServer::pose_watch

use std::net::SocketAddr;
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpListener, UnixListener};
use tokio::sync::{broadcast, watch};
use tokio::task::JoinHandle;
use tokio::time::{Instant, MissedTickBehavior};

use super::controller::{Outgoing, SimController};
use super::frame::{decode_request, FrameError};
use super::report::ReportKind;
use quama_station::pose::Pose;

/// The vendor's command port, which names its Unix socket.
pub const COMMAND_PORT: u16 = 502;

/// The socket file the SDK looks for on `port` inside `dir`.
pub fn uds_path(dir: &Path, port: u16) -> PathBuf {
    dir.join(format!("xarmcontroller_uds_{port}"))
}

/// Where and how fast the server talks.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerConfig {
    /// TCP address of the command channel (port 0 picks a free one).
    pub command_tcp: Option<SocketAddr>,
    /// TCP addresses of report streams.
    pub report_tcp: Vec<(ReportKind, SocketAddr)>,
    /// Directory for the SDK's Unix sockets (all four channels); `None` for none.
    pub uds_dir: Option<PathBuf>,
    /// Packet period per report kind.
    pub rich_period: Duration,
    pub normal_period: Duration,
    pub real_period: Duration,
    /// How often the arm is advanced and feedback pushed.
    pub tick: Duration,
    /// A report writer blocked longer than this drops its connection.
    pub write_timeout: Duration,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            command_tcp: None,
            report_tcp: Vec::new(),
            uds_dir: None,
            rich_period: Duration::from_millis(100),
            normal_period: Duration::from_millis(100),
            real_period: Duration::from_millis(10),
            tick: Duration::from_millis(5),
            write_timeout: Duration::from_secs(5),
        }
    }
}

impl ServerConfig {
    fn period(&self, kind: ReportKind) -> Duration {
        match kind {
            ReportKind::Rich => self.rich_period,
            ReportKind::Normal => self.normal_period,
            ReportKind::Real => self.real_period,
        }
    }
}

/// The arm's pose at a moment of server time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// Seconds since the server started.
    pub t_s: f64,
    pub pose: Pose,
    /// Controller state code (1 moving, 2 ready, 4 stopped).
    pub state: u8,
}

struct Shared {
    controller: Mutex<SimController>,
    origin: Instant,
    pushes: broadcast::Sender<Outgoing>,
    next_conn: AtomicU64,
    config: ServerConfig,
    /// An injected wire fault on the command channel (`drop`, `garbage`, `silence`, or a
    /// disconnection while it lasts).
    wire_fault: Mutex<Option<quama_sim::FaultKind>>,
}

impl Shared {
    fn now_s(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }

    /// The controller, even if a task panicked while holding it (its state is plain data).
    fn lock(&self) -> MutexGuard<'_, SimController> {
        self.controller.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn wire_fault(&self) -> Option<quama_sim::FaultKind> {
        *self.wire_fault.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn send_pushes(&self, pushes: Vec<Outgoing>) {
        for p in pushes {
            // No subscriber means no connection is open: nothing to deliver.
            let _ = self.pushes.send(p);
        }
    }
}

/// A running simulated controller. Dropping it stops the server and removes its sockets.
pub struct SimXArmServer {
    shared: Arc<Shared>,
    tasks: Vec<JoinHandle<()>>,
    command_tcp: Option<SocketAddr>,
    report_tcp: Vec<(ReportKind, SocketAddr)>,
    uds_paths: Vec<PathBuf>,
    pose_rx: watch::Receiver<PoseSample>,
}

impl SimXArmServer {
    /// Binds every configured listener and starts serving.
    pub async fn start(config: ServerConfig, controller: SimController) -> std::io::Result<Self> {
        let first = PoseSample { t_s: 0.0, pose: controller.pose(), state: controller.state() };
        let (pose_tx, pose_rx) = watch::channel(first);
        let (push_tx, _) = broadcast::channel(1024);
        let shared = Arc::new(Shared {
            controller: Mutex::new(controller),
            origin: Instant::now(),
            pushes: push_tx,
            next_conn: AtomicU64::new(1),
            wire_fault: Mutex::new(None),
            config: config.clone(),
        });
        let mut server = SimXArmServer {
            shared: shared.clone(),
            tasks: Vec::new(),
            command_tcp: None,
            report_tcp: Vec::new(),
            uds_paths: Vec::new(),
            pose_rx,
        };
        if let Some(addr) = config.command_tcp {
            let listener = TcpListener::bind(addr).await?;
            server.command_tcp = Some(listener.local_addr()?);
            server.tasks.push(tokio::spawn(accept_tcp(listener, shared.clone(), None)));
        }
        for (kind, addr) in &config.report_tcp {
            let listener = TcpListener::bind(addr).await?;
            server.report_tcp.push((*kind, listener.local_addr()?));
            server.tasks.push(tokio::spawn(accept_tcp(listener, shared.clone(), Some(*kind))));
        }
        if let Some(dir) = &config.uds_dir {
            let channels = [(COMMAND_PORT, None)]
                .into_iter()
                .chain(ReportKind::ALL.map(|k| (k.port(), Some(k))));
            for (port, kind) in channels {
                let path = uds_path(dir, port);
                let listener = bind_uds(&path)?;
                server.uds_paths.push(path);
                server.tasks.push(tokio::spawn(accept_uds(listener, shared.clone(), kind)));
            }
        }
        server.tasks.push(tokio::spawn(tick(shared, pose_tx)));
        Ok(server)
    }

    pub fn command_tcp_addr(&self) -> Option<SocketAddr> {
        self.command_tcp
    }

    pub fn report_tcp_addr(&self, kind: ReportKind) -> Option<SocketAddr> {
        self.report_tcp.iter().find(|(k, _)| *k == kind).map(|(_, a)| *a)
    }

    /// The Unix sockets this server listens on.
    pub fn uds_paths(&self) -> &[PathBuf] {
        &self.uds_paths
    }

    /// The arm's pose, updated every tick.
    pub fn pose_watch(&self) -> watch::Receiver<PoseSample> {
        self.pose_rx.clone()
    }

    /// Runs `f` on the controller (tests use it to look inside or to inject faults).
    /// Sets (or with `None` clears) the wire fault of the command channel: `drop` and
    /// `disconnect` close each connection at its next request, `garbage` answers with bytes
    /// that are no frame, `silence` answers nothing.
    pub fn set_wire_fault(&self, fault: Option<quama_sim::FaultKind>) {
        *self.shared.wire_fault.lock().unwrap_or_else(|poisoned| poisoned.into_inner()) = fault;
    }

    pub fn with_controller<T>(&self, f: impl FnOnce(&mut SimController) -> T) -> T {
        let now = self.shared.now_s();
        let mut c = self.shared.lock();
        c.advance_to(now);
        f(&mut c)
    }

    /// Stops serving and removes the socket files.
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        for task in self.tasks.drain(..) {
            task.abort();
        }
        for path in self.uds_paths.drain(..) {
            if let Err(e) = std::fs::remove_file(&path) {
                tracing::warn!("could not remove {}: {e}", path.display());
            }
        }
    }
}

impl Drop for SimXArmServer {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Binds a Unix socket, replacing a stale socket file but never a live one or another file.
fn bind_uds(path: &Path) -> std::io::Result<UnixListener> {
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        if !meta.file_type().is_socket() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                format!("{} exists and is not a socket", path.display()),
            ));
        }
        if std::os::unix::net::UnixStream::connect(path).is_ok() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::AddrInUse,
                format!("another controller is listening on {}", path.display()),
            ));
        }
        std::fs::remove_file(path)?;
    }
    UnixListener::bind(path)
        .map_err(|e| std::io::Error::new(e.kind(), format!("binding {}: {e}", path.display())))
}

async fn accept_tcp(listener: TcpListener, shared: Arc<Shared>, kind: Option<ReportKind>) {
    loop {
        match listener.accept().await {
            Ok((stream, peer)) => {
                tracing::debug!(%peer, ?kind, "simulated xArm: TCP connection");
                let _ = stream.set_nodelay(true);
                tokio::spawn(serve(stream, shared.clone(), kind));
            }
            Err(e) => {
                tracing::warn!("simulated xArm: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    }
}

async fn accept_uds(listener: UnixListener, shared: Arc<Shared>, kind: Option<ReportKind>) {
    loop {
        match listener.accept().await {
            Ok((stream, _)) => {
                tracing::debug!(?kind, "simulated xArm: Unix connection");
                tokio::spawn(serve(stream, shared.clone(), kind));
            }
            Err(e) => {
                tracing::warn!("simulated xArm: accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    }
}

async fn serve<S>(io: S, shared: Arc<Shared>, kind: Option<ReportKind>)
where
    S: AsyncRead + AsyncWrite + Unpin + Send + 'static,
{
    match kind {
        None => {
            let conn = shared.next_conn.fetch_add(1, Ordering::Relaxed);
            if let Err(reason) = serve_commands(io, conn, &shared).await {
                tracing::info!(conn, "simulated xArm: command connection ended: {reason}");
            }
        }
        Some(kind) => {
            if let Err(reason) = serve_reports(io, kind, &shared).await {
                tracing::info!(kind = kind.name(), "simulated xArm: report stream ended: {reason}");
            }
        }
    }
}

/// Why the simulator stopped serving one connection (logged, never fatal to the server).
#[derive(Debug, thiserror::Error)]
enum ConnectionEnd {
    #[error("read: {0}")]
    Read(#[source] std::io::Error),
    #[error("malformed request: {0}")]
    Malformed(#[from] FrameError),
    #[error("write: {0}")]
    Write(#[source] std::io::Error),
    #[error("peer did not read for {} ms", .limit.as_millis())]
    PeerStalled { limit: Duration },
}

/// Answers requests on one connection and forwards that connection's feedback pushes.
async fn serve_commands<S>(io: S, conn: u64, shared: &Shared) -> Result<(), ConnectionEnd>
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    let (mut rd, mut wr) = tokio::io::split(io);
    let mut pushes = shared.pushes.subscribe();
    let mut buf: Vec<u8> = Vec::with_capacity(256);
    let mut chunk = [0u8; 2048];
    let write_timeout = shared.config.write_timeout;
    loop {
        tokio::select! {
            read = rd.read(&mut chunk) => {
                let n = read.map_err(ConnectionEnd::Read)?;
                if n == 0 {
                    return Ok(());
                }
                buf.extend_from_slice(&chunk[..n]);
                while let Some((req, used)) = decode_request(&buf)? {
                    buf.drain(..used);
                    match shared.wire_fault() {
                        Some(quama_sim::FaultKind::Drop | quama_sim::FaultKind::Disconnect { .. }) => {
                            return Ok(());
                        }
                        Some(quama_sim::FaultKind::Silence) => continue,
                        Some(quama_sim::FaultKind::Garbage) => {
                            write(&mut wr, b"\xde\xad\xbe\xef garbage\r\n", write_timeout).await?;
                            continue;
                        }
                        _ => {}
                    }
                    let (reply, out) = {
                        let mut c = shared.lock();
                        let reply = c.handle(conn, &req, shared.now_s());
                        (reply, c.take_pushes())
                    };
                    if let Some(reply) = reply {
                        write(&mut wr, &reply.encode(), write_timeout).await?;
                    }
                    shared.send_pushes(out);
                }
            }
            push = pushes.recv() => match push {
                Ok(p) if p.conn == conn => write(&mut wr, &p.push.encode(), write_timeout).await?,
                Ok(_) => {}
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    tracing::warn!(conn, "simulated xArm: {n} feedback pushes dropped");
                }
                Err(broadcast::error::RecvError::Closed) => return Ok(()),
            },
        }
    }
}

async fn write<W: AsyncWrite + Unpin>(
    wr: &mut W,
    bytes: &[u8],
    limit: Duration,
) -> Result<(), ConnectionEnd> {
    match tokio::time::timeout(limit, wr.write_all(bytes)).await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err(ConnectionEnd::Write(e)),
        Err(_) => Err(ConnectionEnd::PeerStalled { limit }),
    }
}

/// Streams report packets of `kind` at its period until the peer goes away.
async fn serve_reports<S: AsyncWrite + Unpin>(
    mut io: S,
    kind: ReportKind,
    shared: &Shared,
) -> Result<(), ConnectionEnd> {
    let mut every = tokio::time::interval(shared.config.period(kind));
    every.set_missed_tick_behavior(MissedTickBehavior::Delay);
    loop {
        every.tick().await;
        let packet = {
            let mut c = shared.lock();
            c.advance_to(shared.now_s());
            c.report().encode(kind)
        };
        write(&mut io, &packet, shared.config.write_timeout).await?;
    }
}

/// Advances the arm in real time and publishes pushes and poses.
async fn tick(shared: Arc<Shared>, pose_tx: watch::Sender<PoseSample>) {
    let mut every = tokio::time::interval(shared.config.tick);
    every.set_missed_tick_behavior(MissedTickBehavior::Delay);
    loop {
        every.tick().await;
        let now = shared.now_s();
        let (out, sample) = {
            let mut c = shared.lock();
            c.advance_to(now);
            (c.take_pushes(), PoseSample { t_s: now, pose: c.pose(), state: c.state() })
        };
        shared.send_pushes(out);
        pose_tx.send_replace(sample);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn socket_names_are_the_sdks() {
        // xarm/core/comm/socket_port.py: '/tmp/xarmcontroller_uds_{}'.format(server_port)
        let tmp = Path::new("/tmp");
        assert_eq!(uds_path(tmp, COMMAND_PORT), Path::new("/tmp/xarmcontroller_uds_502"));
        assert_eq!(
            uds_path(tmp, ReportKind::Rich.port()),
            Path::new("/tmp/xarmcontroller_uds_30002")
        );
    }
}
