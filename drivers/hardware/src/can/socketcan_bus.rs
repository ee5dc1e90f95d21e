//! [`SocketCanBus`]: Linux SocketCAN (`can0`, `vcan0`) through the `socketcan` crate's tokio
//! socket, and the conversion between its frames and ours.
//!
//! Opening fails where the kernel has no CAN (errno 97, address family not supported, as in
//! containers and on this project's CI machines): that is a
//! [`CanError::InterfaceUnavailable`] that says so and names the alternatives. The frame
//! conversions are plain functions, tested without a socket.

use async_trait::async_trait;
use socketcan::{EmbeddedFrame, ExtendedId, Id, StandardId};

use super::bus::CanBus;
use super::error::CanError;
use super::frame::{CanFrame, CanId, FrameError};

/// errno EAFNOSUPPORT: the kernel does not know AF_CAN.
const EAFNOSUPPORT: i32 = 97;

pub struct SocketCanBus {
    socket: socketcan::tokio::CanSocket,
    interface: String,
}

impl SocketCanBus {
    /// Opens a raw CAN socket on `interface`; must run inside a tokio runtime.
    pub fn open(interface: &str) -> Result<Self, CanError> {
        let socket = socketcan::tokio::CanSocket::open(interface).map_err(|e| {
            CanError::InterfaceUnavailable {
                backend: "socketcan",
                interface: interface.to_string(),
                reason: describe_open_error(&e),
            }
        })?;
        Ok(SocketCanBus { socket, interface: interface.to_string() })
    }

    pub fn interface(&self) -> &str {
        &self.interface
    }
}

/// Why opening failed, in words a lab engineer can act on.
pub fn describe_open_error(e: &std::io::Error) -> String {
    match e.raw_os_error() {
        Some(EAFNOSUPPORT) => format!(
            "the kernel has no SocketCAN support ({e}); load the can and can_raw modules, \
             or use the slcan or socketcand backend"
        ),
        Some(19) => format!("no such CAN interface ({e}); check `ip link`"),
        _ => e.to_string(),
    }
}

/// Our frame as a `socketcan` frame.
pub fn to_socketcan(frame: &CanFrame) -> Result<socketcan::CanFrame, CanError> {
    // Our ids are range-checked on construction, so socketcan's checks cannot fail on them.
    let out_of_range =
        || FrameError::IdOutOfRange { id: frame.id().raw(), extended: frame.id().is_extended() };
    let id: Id = match frame.id() {
        CanId::Standard(raw) => StandardId::new(raw).map(Id::Standard),
        CanId::Extended(raw) => ExtendedId::new(raw).map(Id::Extended),
    }
    .ok_or_else(out_of_range)?;
    let built = if frame.is_remote() {
        socketcan::CanFrame::new_remote(id, usize::from(frame.dlc()))
    } else {
        socketcan::CanFrame::new(id, frame.data())
    };
    built.ok_or_else(|| CanError::Unsupported {
        backend: "socketcan",
        what: format!("frame {frame}"),
    })
}

/// A `socketcan` frame as ours; error frames are reported, not converted.
pub fn from_socketcan(frame: &socketcan::CanFrame) -> Result<CanFrame, CanError> {
    if let socketcan::CanFrame::Error(err) = frame {
        return Err(CanError::BusErrorFrame { class: err.error_bits() });
    }
    let id = match frame.id() {
        Id::Standard(id) => CanId::standard(id.as_raw())?,
        Id::Extended(id) => CanId::extended(id.as_raw())?,
    };
    if frame.is_remote_frame() {
        Ok(CanFrame::remote(id, frame.dlc() as u8)?)
    } else {
        Ok(CanFrame::new(id, frame.data())?)
    }
}

#[async_trait]
impl CanBus for SocketCanBus {
    async fn recv(&mut self) -> Result<CanFrame, CanError> {
        let frame = self
            .socket
            .read_frame()
            .await
            .map_err(|e| CanError::io(format!("socketcan read on {}", self.interface), e))?;
        from_socketcan(&frame)
    }

    async fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        let frame = to_socketcan(frame)?;
        self.socket
            .write_frame(frame)
            .await
            .map_err(|e| CanError::io(format!("socketcan write on {}", self.interface), e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_both_ways() {
        let frames = [
            CanFrame::new(CanId::Standard(0x181), &[0x10, 0x27, 0, 0, 1]).unwrap(),
            CanFrame::new(CanId::Extended(0x1ABC_DEF0), &[]).unwrap(),
            CanFrame::remote(CanId::Standard(0x601), 4).unwrap(),
        ];
        for frame in frames {
            let theirs = to_socketcan(&frame).unwrap();
            assert_eq!(theirs.is_extended(), frame.id().is_extended());
            assert_eq!(theirs.is_remote_frame(), frame.is_remote());
            assert_eq!(from_socketcan(&theirs).unwrap(), frame);
        }
    }

    #[test]
    fn error_frames_are_reported() {
        let err = socketcan::CanErrorFrame::new_error(0x0000_0004, &[0; 8]).unwrap();
        let frame = socketcan::CanFrame::Error(err);
        assert!(matches!(from_socketcan(&frame), Err(CanError::BusErrorFrame { .. })));
    }

    #[tokio::test]
    async fn opening_without_kernel_can_is_a_typed_error() {
        // On a machine with SocketCAN and no such interface this still fails (ENODEV).
        match SocketCanBus::open("quama-nonexistent0") {
            Err(CanError::InterfaceUnavailable { backend: "socketcan", interface, reason }) => {
                assert_eq!(interface, "quama-nonexistent0");
                assert!(!reason.is_empty());
            }
            Err(other) => panic!("unexpected error {other}"),
            Ok(_) => panic!("opened a CAN interface that does not exist"),
        }
    }

    #[test]
    fn errno_97_names_the_missing_kernel_support() {
        let reason = describe_open_error(&std::io::Error::from_raw_os_error(97));
        assert!(reason.contains("no SocketCAN support"), "{reason}");
        assert!(reason.contains("slcan"), "{reason}");
    }
}
