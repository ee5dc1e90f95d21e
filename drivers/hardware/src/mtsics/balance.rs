//! [`MtSicsBalance`]: an MT-SICS balance as a station [`Scale`].
//!
//! Readings are stamped with station time: the balance holds a [`StationClock`] (for a
//! hardware station, a clone of the run loop's [`quama_station::WallClock`], which shares its
//! origin). MT-SICS replies carry no time of their own, so a reading is stamped with the
//! earliest time its weight can have been sampled, never its arrival: a polled weight with
//! the time its `SI` was sent (the balance weighs after it hears the command), a streamed
//! one with the time the previous read returned (every line that had arrived by then was
//! consumed). A slow or silent balance then shows as an old reading, which the safety
//! monitor's staleness check catches; stamped on arrival, every reading looked fresh.
//!
//! [`ReadMode::Poll`] sends `SI` for every read; [`ReadMode::Stream`] starts `SIR` on the
//! first read and then returns the newest streamed line, dropping older ones, which halves
//! the round trips on a slow serial line. `tare` and `zero` use the stable commands `T` and
//! `Z` (a stream is stopped with `@` first and restarted by the next read). Overload and
//! underload come back as readings with that status and `grams` 0.0, not as errors: they are
//! states of the balance that the safety monitor judges.

use async_trait::async_trait;
use tokio::io::{AsyncRead, AsyncWrite};

use super::client::{ClientConfig, MtSicsClient, Weighing};
use super::error::MtSicsError;
use super::transport::{connect_tcp, open_serial, SerialSettings};
use quama_station::clock::StationClock;
use quama_station::config::MtsicsLink;
use quama_station::scale::{Scale, ScaleError, ScaleInfo, ScaleReading, WeightStatus};

/// How [`MtSicsBalance::read`] gets its weight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReadMode {
    /// `SI` per read.
    #[default]
    Poll,
    /// One `SIR` stream, newest line per read.
    Stream,
}

/// Any byte stream a balance can be reached over.
pub trait Link: AsyncRead + AsyncWrite + Unpin + Send {}
impl<T: AsyncRead + AsyncWrite + Unpin + Send> Link for T {}

/// Where a balance is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// `host:port` of the balance's Ethernet interface.
    Tcp(String),
    Serial(SerialSettings),
}

/// Where a station file's MT-SICS section says the balance is.
impl From<MtsicsLink> for Endpoint {
    fn from(link: MtsicsLink) -> Self {
        match link {
            MtsicsLink::Tcp(address) => Endpoint::Tcp(address),
            MtsicsLink::Serial(serial) => {
                Endpoint::Serial(SerialSettings { path: serial.port, baud_rate: serial.baud })
            }
        }
    }
}

/// Connects a client to `endpoint`; TCP connects within the reply timeout.
pub async fn connect(
    endpoint: &Endpoint,
    config: ClientConfig,
) -> Result<MtSicsClient<Box<dyn Link>>, MtSicsError> {
    let link: Box<dyn Link> = match endpoint {
        Endpoint::Tcp(address) => Box::new(connect_tcp(address, config.reply_timeout).await?),
        Endpoint::Serial(settings) => Box::new(open_serial(settings).await?),
    };
    Ok(MtSicsClient::new(link, config))
}

/// An MT-SICS balance behind the [`Scale`] trait.
#[derive(Debug)]
pub struct MtSicsBalance<T, C> {
    client: MtSicsClient<T>,
    clock: C,
    mode: ReadMode,
    info: ScaleInfo,
    /// When the previous read returned (station time), while streaming.
    last_read_s: Option<f64>,
}

impl<T, C> MtSicsBalance<T, C>
where
    T: AsyncRead + AsyncWrite + Unpin + Send,
    C: StationClock,
{
    pub fn new(client: MtSicsClient<T>, clock: C, mode: ReadMode) -> Self {
        MtSicsBalance { client, clock, mode, info: ScaleInfo::UNDECLARED, last_read_s: None }
    }

    /// What the station file declares of this balance (MT-SICS does not report it in the
    /// commands this client sends).
    pub fn with_info(mut self, info: ScaleInfo) -> Self {
        self.info = info;
        self
    }

    /// The client, for commands beyond the trait (`I2`, `I4`, `TI`, `ZI`).
    pub fn client(&mut self) -> &mut MtSicsClient<T> {
        &mut self.client
    }

    /// A weight and the earliest station time it can have been sampled at.
    async fn weigh(&mut self) -> Result<(Weighing, f64), MtSicsError> {
        let asked_s = self.clock.now_s();
        match self.mode {
            ReadMode::Poll => Ok((self.client.weight_now().await?, asked_s)),
            ReadMode::Stream => {
                let since_s = self.last_read_s.unwrap_or(asked_s);
                self.client.start_streaming().await?;
                let weighing = self.client.latest_streamed().await?;
                self.last_read_s = Some(self.clock.now_s());
                Ok((weighing, since_s))
            }
        }
    }
}

/// A weighing stamped at `time_s` as a station reading.
pub fn to_reading(weighing: Weighing, time_s: f64) -> ScaleReading {
    let (grams, status) = match weighing {
        Weighing::Stable { grams } => (grams, WeightStatus::Stable),
        Weighing::Dynamic { grams } => (grams, WeightStatus::Dynamic),
        Weighing::Overload => (0.0, WeightStatus::Overload),
        Weighing::Underload => (0.0, WeightStatus::Underload),
    };
    ScaleReading { time_s, grams, status }
}

#[async_trait]
impl<T, C> Scale for MtSicsBalance<T, C>
where
    T: AsyncRead + AsyncWrite + Unpin + Send,
    C: StationClock,
{
    fn info(&self) -> ScaleInfo {
        self.info
    }

    async fn read(&mut self) -> Result<ScaleReading, ScaleError> {
        let (weighing, sampled_s) = self.weigh().await?;
        Ok(to_reading(weighing, sampled_s))
    }

    async fn tare(&mut self) -> Result<(), ScaleError> {
        // Tare and zero stop a stream: lines before them are of another zero.
        self.last_read_s = None;
        self.client.tare().await?;
        Ok(())
    }

    async fn zero(&mut self) -> Result<(), ScaleError> {
        self.last_read_s = None;
        self.client.zero().await?;
        Ok(())
    }
}
