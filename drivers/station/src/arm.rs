//! The [`Arm`] trait: what the run loop needs of a robot arm holding a source container.
//!
//! Commands are pose targets streamed at the control rate (servo style); the arm follows
//! them under its own velocity and acceleration limits. Implementations: the simulator's
//! arm (`quama-sim`) and the xArm client (`quama-hardware`).

use async_trait::async_trait;

use crate::pose::Pose;

/// A robot arm that holds the source container at its end effector.
#[async_trait]
pub trait Arm: Send {
    /// The end-effector pose the arm reports now.
    async fn pose(&mut self) -> Result<Pose, ArmError>;
    /// Sets the pose the arm moves towards; returns without waiting for it to arrive.
    async fn command_pose(&mut self, target: Pose) -> Result<(), ArmError>;
    /// Stops motion where it is (decelerating within the arm's limits).
    async fn stop(&mut self) -> Result<(), ArmError>;
    /// Clears a controller error or warning so that the arm can move again: the executor
    /// calls it once when righting the container after a trip fails. Arms without error
    /// states have nothing to clear.
    async fn recover(&mut self) -> Result<(), ArmError> {
        Ok(())
    }
}

/// Why an arm could not do what was asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ArmError {
    #[error("arm connection lost: {0}")]
    Disconnected(String),
    #[error("arm did not answer within {timeout_ms} ms ({what})")]
    Timeout { what: String, timeout_ms: u64 },
    #[error("arm controller error {code}: {meaning}")]
    Controller { code: u8, meaning: String },
    #[error("arm controller warning {code}: {meaning}")]
    Warning { code: u8, meaning: String },
    #[error("pose target outside the workspace: {0}")]
    Workspace(String),
    #[error("arm protocol error: {0}")]
    Protocol(String),
    #[error("arm I/O error: {0}")]
    Io(String),
}
