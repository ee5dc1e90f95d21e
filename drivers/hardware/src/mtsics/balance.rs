//! [`MtSicsBalance`]: an MT-SICS balance as a station [`Scale`].
//!
//! Readings are stamped with station time: the balance holds a [`StationClock`] (for a
//! hardware station, a clone of the run loop's [`quama_station::WallClock`], which shares its
//! origin) and reads it when the reply line has arrived, so a reading's `time_s` is on the
//! same time base as everything else the engine records, and no later than the weight it
//! carries. MT-SICS replies carry no time of their own.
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
use quama_station::scale::{Scale, ScaleError, ScaleReading, WeightStatus};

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
}

impl<T, C> MtSicsBalance<T, C>
where
    T: AsyncRead + AsyncWrite + Unpin + Send,
    C: StationClock,
{
    pub fn new(client: MtSicsClient<T>, clock: C, mode: ReadMode) -> Self {
        MtSicsBalance { client, clock, mode }
    }

    /// The client, for commands beyond the trait (`I2`, `I4`, `TI`, `ZI`).
    pub fn client(&mut self) -> &mut MtSicsClient<T> {
        &mut self.client
    }

    async fn weigh(&mut self) -> Result<Weighing, MtSicsError> {
        match self.mode {
            ReadMode::Poll => self.client.weight_now().await,
            ReadMode::Stream => {
                self.client.start_streaming().await?;
                self.client.latest_streamed().await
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
    async fn read(&mut self) -> Result<ScaleReading, ScaleError> {
        let weighing = self.weigh().await?;
        Ok(to_reading(weighing, self.clock.now_s()))
    }

    async fn tare(&mut self) -> Result<(), ScaleError> {
        self.client.tare().await?;
        Ok(())
    }

    async fn zero(&mut self) -> Result<(), ScaleError> {
        self.client.zero().await?;
        Ok(())
    }
}
