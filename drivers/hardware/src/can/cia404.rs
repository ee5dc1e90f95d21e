//! CiA 404-style load-cell process data: the TPDO that carries the net weight.
//!
//! After NMT start a load cell sends TPDO1 on COB-ID `0x180 + node` (cyclically, e.g. every
//! 100 ms): the net weight as INTEGER32 little-endian in counts, then a status byte. Vendors
//! differ in where the status byte sits and what its bits mean, so both are configuration
//! ([`TpdoLayout`], [`StatusBits`]); the defaults are this project's reference load cell
//! (`tests/peers/load_cell.eds`): weight at bytes 0..4, status at byte 4, bit 0 stable,
//! bit 1 overload, bit 2 underload, bit 7 fault. A frame of only four bytes has no status
//! byte; the load cell then judges stability from a window of readings instead.
//!
//! Counts become grams by [`Scaling`]: counts per gram, or decimal digits (object 0x6132:
//! `grams = counts / 10^digits`).

use serde::{Deserialize, Serialize};

use super::error::{CanError, ConfigError};
use super::frame::CanFrame;

/// How counts become grams.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Scaling {
    /// `grams = counts / counts_per_g`; must be finite and non-zero.
    CountsPerGram(f64),
    /// `grams = counts / 10^digits` (CiA 404 decimal digits, 0x6132), 0 to 9.
    DecimalDigits(u8),
}

impl Scaling {
    /// Checks the scale factor: a zero, non-finite or absurd factor is a configuration error.
    pub fn validate(&self) -> Result<(), ConfigError> {
        match *self {
            Scaling::CountsPerGram(c) if !c.is_finite() || c == 0.0 => {
                Err(ConfigError::CountsPerGram { counts_per_g: c })
            }
            Scaling::DecimalDigits(d) if d > 9 => Err(ConfigError::DecimalDigits { digits: d }),
            _ => Ok(()),
        }
    }

    pub fn grams(&self, counts: i32) -> f64 {
        match *self {
            Scaling::CountsPerGram(c) => f64::from(counts) / c,
            Scaling::DecimalDigits(d) => f64::from(counts) / 10f64.powi(i32::from(d)),
        }
    }
}

/// Where the weight and status sit in the TPDO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TpdoLayout {
    /// First byte of the INTEGER32 little-endian net weight.
    pub weight_offset: usize,
    /// The status byte, if the TPDO maps one; a shorter frame simply has none.
    pub status_offset: Option<usize>,
}

impl Default for TpdoLayout {
    fn default() -> Self {
        TpdoLayout { weight_offset: 0, status_offset: Some(4) }
    }
}

/// The meaning of the status byte's bits: a reading is in a state when `status & mask != 0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct StatusBits {
    pub stable_mask: u8,
    pub overload_mask: u8,
    pub underload_mask: u8,
    /// Any of these bits set: the cell reports a fault and the reading carries no weight.
    pub fault_mask: u8,
}

impl Default for StatusBits {
    fn default() -> Self {
        StatusBits {
            stable_mask: 0x01,
            overload_mask: 0x02,
            underload_mask: 0x04,
            fault_mask: 0x80,
        }
    }
}

/// What the status byte says, in order of precedence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    Fault,
    Overload,
    Underload,
    Stable,
    Dynamic,
}

impl StatusBits {
    pub fn classify(&self, status: u8) -> CellState {
        if status & self.fault_mask != 0 {
            CellState::Fault
        } else if status & self.overload_mask != 0 {
            CellState::Overload
        } else if status & self.underload_mask != 0 {
            CellState::Underload
        } else if status & self.stable_mask != 0 {
            CellState::Stable
        } else {
            CellState::Dynamic
        }
    }
}

/// One decoded TPDO: the net weight in counts and the status byte if present.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WeightSample {
    pub counts: i32,
    pub status: Option<u8>,
}

/// Decodes the weight TPDO. The caller has already matched the COB-ID.
pub fn decode_tpdo(frame: &CanFrame, layout: &TpdoLayout) -> Result<WeightSample, CanError> {
    let bad =
        |reason: &str| CanError::BadWeightFrame { frame: frame.to_string(), reason: reason.into() };
    if frame.is_remote() {
        return Err(bad("a remote request carries no weight"));
    }
    let data = frame.data();
    let weight = data
        .get(layout.weight_offset..layout.weight_offset.saturating_add(4))
        .ok_or_else(|| bad("too short for a 32-bit weight"))?;
    let counts = i32::from_le_bytes([weight[0], weight[1], weight[2], weight[3]]);
    let status = layout.status_offset.and_then(|at| data.get(at).copied());
    Ok(WeightSample { counts, status })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::frame::CanId;

    fn tpdo(data: &[u8]) -> CanFrame {
        CanFrame::new(CanId::Standard(0x181), data).unwrap()
    }

    #[test]
    fn decodes_weight_and_status() {
        let layout = TpdoLayout::default();
        // 0x00002710 = 10000 counts, status 0x01.
        let s = decode_tpdo(&tpdo(&[0x10, 0x27, 0x00, 0x00, 0x01]), &layout).unwrap();
        assert_eq!(s, WeightSample { counts: 10_000, status: Some(1) });
        let s = decode_tpdo(&tpdo(&[0xFF, 0xFF, 0xFF, 0xFF]), &layout).unwrap();
        assert_eq!(s, WeightSample { counts: -1, status: None });
        let shifted = TpdoLayout { weight_offset: 2, status_offset: Some(0) };
        let s = decode_tpdo(&tpdo(&[0x03, 0x00, 0x2C, 0x01, 0x00, 0x00]), &shifted).unwrap();
        assert_eq!(s, WeightSample { counts: 300, status: Some(3) });
    }

    #[test]
    fn rejects_frames_without_a_weight() {
        let layout = TpdoLayout::default();
        assert!(matches!(
            decode_tpdo(&tpdo(&[1, 2, 3]), &layout),
            Err(CanError::BadWeightFrame { .. })
        ));
        let rtr = CanFrame::remote(CanId::Standard(0x181), 5).unwrap();
        assert!(decode_tpdo(&rtr, &layout).is_err());
        let far = TpdoLayout { weight_offset: usize::MAX, status_offset: None };
        assert!(decode_tpdo(&tpdo(&[0; 8]), &far).is_err());
    }

    #[test]
    fn scales_counts_to_grams() {
        assert_eq!(Scaling::DecimalDigits(2).grams(12_345), 123.45);
        assert_eq!(Scaling::DecimalDigits(0).grams(-7), -7.0);
        assert_eq!(Scaling::CountsPerGram(50.0).grams(1_000), 20.0);
        assert!(Scaling::CountsPerGram(0.0).validate().is_err());
        assert!(Scaling::CountsPerGram(f64::NAN).validate().is_err());
        assert!(Scaling::DecimalDigits(10).validate().is_err());
        assert!(Scaling::DecimalDigits(3).validate().is_ok());
    }

    #[test]
    fn classifies_status_bits_with_precedence() {
        let bits = StatusBits::default();
        assert_eq!(bits.classify(0x00), CellState::Dynamic);
        assert_eq!(bits.classify(0x01), CellState::Stable);
        assert_eq!(bits.classify(0x03), CellState::Overload);
        assert_eq!(bits.classify(0x05), CellState::Underload);
        assert_eq!(bits.classify(0x81), CellState::Fault);
        let inverted = StatusBits { stable_mask: 0x10, ..bits };
        assert_eq!(inverted.classify(0x01), CellState::Dynamic);
    }
}
