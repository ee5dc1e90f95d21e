//! Classic CAN 2.0 frames: an identifier (11-bit standard or 29-bit extended) and up to eight
//! data bytes, or a remote request with a length code.
//!
//! [`CanFrame`] is this crate's own frame type, independent of any transport, so that every
//! codec (slcan, socketcand, candump logs, CANopen) is a pure function of bytes and frames and
//! tests without a socket. Constructors validate: an identifier out of range or more than
//! eight data bytes is a [`FrameError`], never a panic. CAN FD is out of scope (a load cell
//! speaks classic CAN); codecs report FD input as unsupported.

use std::fmt;

/// Largest standard (11-bit) identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;
/// Largest extended (29-bit) identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;
/// Most data bytes a classic CAN frame carries.
pub const MAX_DATA_LEN: usize = 8;

/// A frame identifier, standard or extended. The value is checked on construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CanId {
    Standard(u16),
    Extended(u32),
}

impl CanId {
    pub fn standard(id: u16) -> Result<Self, FrameError> {
        if id > MAX_STANDARD_ID {
            return Err(FrameError::IdOutOfRange { id: u32::from(id), extended: false });
        }
        Ok(CanId::Standard(id))
    }

    pub fn extended(id: u32) -> Result<Self, FrameError> {
        if id > MAX_EXTENDED_ID {
            return Err(FrameError::IdOutOfRange { id, extended: true });
        }
        Ok(CanId::Extended(id))
    }

    /// The numeric identifier without format flags.
    pub fn raw(&self) -> u32 {
        match *self {
            CanId::Standard(id) => u32::from(id),
            CanId::Extended(id) => id,
        }
    }

    pub fn is_extended(&self) -> bool {
        matches!(self, CanId::Extended(_))
    }
}

impl fmt::Display for CanId {
    /// Three hex digits for standard, eight for extended: the candump convention.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            CanId::Standard(id) => write!(f, "{id:03X}"),
            CanId::Extended(id) => write!(f, "{id:08X}"),
        }
    }
}

/// A classic CAN data frame or remote transmission request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    dlc: u8,
    data: [u8; MAX_DATA_LEN],
    remote: bool,
}

impl CanFrame {
    /// A data frame carrying `data` (at most eight bytes).
    pub fn new(id: CanId, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > MAX_DATA_LEN {
            return Err(FrameError::TooLong { len: data.len() });
        }
        let mut bytes = [0u8; MAX_DATA_LEN];
        bytes[..data.len()].copy_from_slice(data);
        Ok(CanFrame { id, dlc: data.len() as u8, data: bytes, remote: false })
    }

    /// A data frame from a fixed-size array: the length is checked at compile time.
    pub const fn from_array<const N: usize>(id: CanId, data: [u8; N]) -> Self {
        const { assert!(N <= MAX_DATA_LEN, "a classic CAN frame carries at most 8 bytes") };
        let mut bytes = [0u8; MAX_DATA_LEN];
        let mut i = 0;
        while i < N {
            bytes[i] = data[i];
            i += 1;
        }
        CanFrame { id, dlc: N as u8, data: bytes, remote: false }
    }

    /// A remote request for `dlc` bytes (at most eight); it carries no data.
    pub fn remote(id: CanId, dlc: u8) -> Result<Self, FrameError> {
        if usize::from(dlc) > MAX_DATA_LEN {
            return Err(FrameError::TooLong { len: usize::from(dlc) });
        }
        Ok(CanFrame { id, dlc, data: [0; MAX_DATA_LEN], remote: true })
    }

    pub fn id(&self) -> CanId {
        self.id
    }

    /// Data length code: the byte count of a data frame, the requested count of a remote one.
    pub fn dlc(&self) -> u8 {
        self.dlc
    }

    /// The data bytes (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..usize::from(self.dlc)]
        }
    }

    pub fn is_remote(&self) -> bool {
        self.remote
    }
}

impl fmt::Display for CanFrame {
    /// candump's compact form: `181#0A1B2C3D`, `601#R`, `601#R4`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}#", self.id)?;
        if self.remote {
            f.write_str("R")?;
            if self.dlc > 0 {
                write!(f, "{}", self.dlc)?;
            }
            return Ok(());
        }
        for byte in self.data() {
            write!(f, "{byte:02X}")?;
        }
        Ok(())
    }
}

/// A frame that cannot exist on a classic CAN bus.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    #[error("CAN id {id:#X} out of range for a {} identifier", if *extended { "29-bit extended" } else { "11-bit standard" })]
    IdOutOfRange { id: u32, extended: bool },
    #[error("{len} data bytes; a classic CAN frame carries at most 8")]
    TooLong { len: usize },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_range_checked() {
        assert!(CanId::standard(0x7FF).is_ok());
        assert_eq!(
            CanId::standard(0x800),
            Err(FrameError::IdOutOfRange { id: 0x800, extended: false })
        );
        assert!(CanId::extended(0x1FFF_FFFF).is_ok());
        assert!(CanId::extended(0x2000_0000).is_err());
    }

    #[test]
    fn data_frames_hold_at_most_eight_bytes() {
        let id = CanId::standard(0x181).unwrap();
        assert_eq!(CanFrame::new(id, &[1, 2, 3]).unwrap().data(), &[1, 2, 3]);
        assert_eq!(CanFrame::new(id, &[0; 9]), Err(FrameError::TooLong { len: 9 }));
        assert_eq!(CanFrame::remote(id, 9), Err(FrameError::TooLong { len: 9 }));
    }

    #[test]
    fn display_is_candump_compact_form() {
        let std_id = CanId::standard(0x181).unwrap();
        let frame = CanFrame::new(std_id, &[0x0A, 0x1B, 0x2C, 0x3D]).unwrap();
        assert_eq!(frame.to_string(), "181#0A1B2C3D");
        let rtr = CanFrame::remote(CanId::standard(0x601).unwrap(), 0).unwrap();
        assert_eq!(rtr.to_string(), "601#R");
        let ext = CanFrame::remote(CanId::extended(0x1234).unwrap(), 4).unwrap();
        assert_eq!(ext.to_string(), "00001234#R4");
        assert!(ext.data().is_empty());
    }
}
