//! Learning side of quama-dose: demonstration records and the learned networks (skill
//! policy, delta Quantity Prediction Model). Knows tensors and records, nothing of robots.
//!
//! - [`demo`]: per-tick demonstration frames and episodes, in LeRobot's feature layout.

pub mod demo;
