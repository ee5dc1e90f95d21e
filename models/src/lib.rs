//! Learning side of quama-dose: demonstration records and the learned networks (skill
//! policy, delta Quantity Prediction Model) and the planner that combines them (MPAR).
//! Knows tensors and records, nothing of robots.
//!
//! - [`demo`]: per-tick demonstration frames and episodes, in LeRobot's feature layout.
//! - [`dataset`]: LeRobot v3.0 datasets on disk (parquet), written and read.
//! - [`qpm`]: the Quantity Prediction Model (delta and absolute variants).
//! - [`mpar`]: Model Predictive Action Refinement over the QPM, naive and as a tree.
//! - [`policy`]: the goal-weighted skill policy (chunk regressor and diffusion heads).
//! - [`train`]: training, weight files and model cards.

pub mod dataset;
pub mod demo;
pub mod files;
pub mod mpar;
pub mod policy;
pub mod qpm;
pub mod train;
