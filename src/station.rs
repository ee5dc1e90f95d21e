//! Hardware stations for `quama-dose run --station FILE`: the engine's [`Station`] built from
//! a station file's xArm and MT-SICS or CAN balance. This lives in the binary because the
//! engine knows nothing of TCP, serial ports or CAN; it sees only the traits.
//!
//! One [`WallClock`] is cloned into the balance and the run loop, so readings and ticks share
//! a time base. There is no gripper protocol in our notes, so the arm holds one source
//! container at a time, the one the operator loaded: [`HeldSource`] lets a pour use the slot
//! the station file marks as `held` and stops any other with what the operator must do.

use std::time::Duration;

use anyhow::{bail, Context};
use async_trait::async_trait;
use quama_engine::language::station_file::{ArmConfig, BalanceConfig, StationFile};
use quama_engine::run::station::{SourceError, SourceHandler, Station};
use quama_hardware::can::station::CanConfig;
use quama_hardware::can::{
    open_bus, CanBackend as DriverCanBackend, CanLoadCell, CanLoadCellConfig,
};
use quama_hardware::mtsics::station::MtsicsConfig;
use quama_hardware::mtsics::{self, ClientConfig, Endpoint, MtSicsBalance, ReadMode};
use quama_hardware::xarm::{XArm, XArmConfig};
use quama_station::{Scale, WallClock};

/// Connects to the station file's arm and balance.
pub async fn connect(file: &StationFile) -> anyhow::Result<Station> {
    let ArmConfig::Xarm(arm) = &file.arm else {
        bail!("station '{}' has a simulated arm: run it without --station hardware", file.station)
    };
    if arm.tool_offset_mm.iter().any(|v| *v != 0.0) {
        // The protocol notes this driver was built from do not cover setting the TCP
        // offset, so it is not sent; poses are those the controller reports.
        eprintln!(
            "warning: station '{}': tool_offset_mm {:?} is not sent to the xArm; set the same \
             TCP offset on the controller, or poses will refer to its current tool centre point",
            file.station, arm.tool_offset_mm
        );
    }
    let clock = WallClock::new();
    let config = XArmConfig::from_station(arm)?;
    let address = config.address.clone();
    let xarm = XArm::connect(config).await.with_context(|| format!("xArm at {address}"))?;
    let scale = connect_balance(file, &clock).await?;
    Ok(Station {
        arm: Box::new(xarm),
        scale,
        clock: Box::new(clock),
        sources: Box::new(HeldSource { held: arm.held.clone() }),
        planning_clock: Some(crate::planning_clock()),
    })
}

async fn connect_balance(file: &StationFile, clock: &WallClock) -> anyhow::Result<Box<dyn Scale>> {
    match &file.balance {
        BalanceConfig::Sim(_) => bail!(
            "station '{}' pairs an xArm with a simulated balance; give it a real balance",
            file.station
        ),
        BalanceConfig::Mtsics(m) => connect_mtsics(m, clock).await,
        BalanceConfig::Can(c) => connect_can(c, clock).await,
    }
}

async fn connect_mtsics(m: &MtsicsConfig, clock: &WallClock) -> anyhow::Result<Box<dyn Scale>> {
    let endpoint = Endpoint::from(m.link().map_err(|p| anyhow::anyhow!(p.message))?);
    let client = mtsics::connect(&endpoint, ClientConfig::default())
        .await
        .with_context(|| format!("MT-SICS balance at {endpoint:?}"))?;
    let balance = MtSicsBalance::new(client, clock.clone(), ReadMode::Poll);
    Ok(Box::new(balance.with_info(m.scale_info())))
}

/// The driver's CAN backend of a station file's CAN section (whose check already
/// required the fields each backend needs).
fn can_backend(c: &CanConfig) -> anyhow::Result<DriverCanBackend> {
    let link =
        c.link().map_err(|m| anyhow::anyhow!("the CAN load cell's backend needs `{}`", m.field))?;
    Ok(DriverCanBackend::from(link))
}

async fn connect_can(c: &CanConfig, clock: &WallClock) -> anyhow::Result<Box<dyn Scale>> {
    let config = CanLoadCellConfig::from_station(c)?;
    let bus = open_bus(&can_backend(c)?, None).await.context("opening the CAN bus")?;
    let clock = clock.clone();
    let cell = CanLoadCell::start(bus, config, move || quama_station::StationClock::now_s(&clock))
        .await
        .context("starting the CAN load cell")?;
    Ok(Box::new(cell.with_info(c.scale_info())))
}

/// The one container the operator loaded into the gripper.
struct HeldSource {
    /// The slot the station file marks as held.
    held: Option<String>,
}

#[async_trait]
impl SourceHandler for HeldSource {
    async fn pick(&mut self, slot: &str) -> Result<(), SourceError> {
        match &self.held {
            Some(held) if held.eq_ignore_ascii_case(slot) => Ok(()),
            Some(held) => Err(SourceError::NeedsOperator(format!(
                "this xArm has no gripper control: it holds the container of slot {held}, but \
                 the step pours from slot {slot}. Load slot {slot}'s container into the \
                 gripper, set `held: {slot}` in the station file's arm section, and run again"
            ))),
            None => Err(SourceError::NeedsOperator(format!(
                "this xArm has no gripper control: load slot {slot}'s container into the \
                 gripper, set `held: {slot}` in the station file's arm section, and run again"
            ))),
        }
    }

    async fn put_back(&mut self) -> Result<(), SourceError> {
        // The container stays in the gripper: only the operator can take it out.
        Ok(())
    }
}

/// How long connecting may take before `run` gives up (each driver also bounds its own).
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(20);

#[cfg(test)]
mod tests {
    use super::*;
    use quama_hardware::can::station::CanBackend;

    fn can(backend: CanBackend) -> CanConfig {
        CanConfig {
            backend,
            interface: None,
            port: None,
            address: None,
            channel: None,
            bitrate: None,
            node_id: 5,
            counts_per_gram: Some(100.0),
            scale_g_per_count: None,
            decimal_digits: None,
            capacity_g: 1000.0,
            resolution_g: None,
        }
    }

    #[test]
    fn can_sections_map_to_driver_backends_or_name_what_is_missing() {
        let socketcand = CanConfig {
            address: Some("127.0.0.1:29536".into()),
            channel: Some("vcan0".into()),
            ..can(CanBackend::Socketcand)
        };
        assert!(matches!(
            can_backend(&socketcand).unwrap(),
            DriverCanBackend::Socketcand { address, channel, .. }
                if address == "127.0.0.1:29536" && channel == "vcan0"
        ));
        let slcan = CanConfig {
            port: Some("/dev/ttyACM0".into()),
            bitrate: Some(500_000),
            ..can(CanBackend::Slcan)
        };
        assert!(matches!(
            can_backend(&slcan).unwrap(),
            DriverCanBackend::Slcan { bitrate_bps: 500_000, .. }
        ));
        let error = can_backend(&can(CanBackend::Socketcan)).unwrap_err();
        assert!(error.to_string().contains("`interface`"), "{error}");
        let error =
            can_backend(&CanConfig { port: Some("/dev/x".into()), ..can(CanBackend::Slcan) })
                .unwrap_err();
        assert!(error.to_string().contains("bitrate"), "{error}");
    }

    #[tokio::test]
    async fn picks_only_the_held_slot_and_says_what_to_load() {
        let mut source = HeldSource { held: Some("A".into()) };
        assert_eq!(source.pick("a").await, Ok(()));
        assert_eq!(source.put_back().await, Ok(()));
        let refused = source.pick("B").await.unwrap_err().to_string();
        assert!(refused.contains("holds the container of slot A"), "{refused}");
        assert!(refused.contains("held: B"), "{refused}");
        let mut none = HeldSource { held: None };
        assert!(none.pick("A").await.unwrap_err().to_string().contains("load slot A's container"));
    }
}
