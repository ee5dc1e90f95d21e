//! The CANopen services a load cell needs: NMT commands and expedited SDO transfers.
//!
//! NMT: COB-ID 0, data `[command, node]` (`0x01` start, `0x02` stop, `0x80` pre-operational,
//! `0x81` reset node, `0x82` reset communication). SDO client requests go to `0x600 + node`,
//! the server answers on `0x580 + node`. Expedited download (write of 1 to 4 bytes):
//! `[0x23 | (4 - n) << 2, index lo, index hi, subindex, data..]`, answered `0x60`. Upload
//! (read): `[0x40, index, subindex]`, answered `0x43 | (4 - n) << 2` with the data inline
//! (or `0x42` with the size unstated). `0x80` aborts, with a 32-bit abort code. Segmented
//! transfers are not needed for a load cell's 32-bit objects and are reported as such.
//!
//! Everything here is a pure function of frames; [`CanLoadCell`](super::CanLoadCell) does the
//! request/response over a bus.

use super::frame::{CanFrame, CanId};

/// A CANopen node id, 1 to 127.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(try_from = "u8", into = "u8")]
pub struct NodeId(u8);

impl NodeId {
    pub fn new(id: u8) -> Result<Self, SdoError> {
        if (1..=127).contains(&id) {
            Ok(NodeId(id))
        } else {
            Err(SdoError::BadNodeId { id })
        }
    }

    pub fn get(&self) -> u8 {
        self.0
    }

    /// COB-ID of TPDO1 (`0x180 + node`).
    pub fn tpdo1(&self) -> CanId {
        CanId::Standard(0x180 + u16::from(self.0))
    }

    fn sdo_request(&self) -> CanId {
        CanId::Standard(0x600 + u16::from(self.0))
    }

    fn sdo_response(&self) -> CanId {
        CanId::Standard(0x580 + u16::from(self.0))
    }
}

impl TryFrom<u8> for NodeId {
    type Error = SdoError;
    fn try_from(id: u8) -> Result<Self, SdoError> {
        NodeId::new(id)
    }
}

impl From<NodeId> for u8 {
    fn from(id: NodeId) -> u8 {
        id.0
    }
}

/// NMT state commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtCommand {
    Start,
    Stop,
    PreOperational,
    ResetNode,
    ResetCommunication,
}

/// The NMT frame commanding `node`.
pub fn nmt(command: NmtCommand, node: NodeId) -> CanFrame {
    let code = match command {
        NmtCommand::Start => 0x01,
        NmtCommand::Stop => 0x02,
        NmtCommand::PreOperational => 0x80,
        NmtCommand::ResetNode => 0x81,
        NmtCommand::ResetCommunication => 0x82,
    };
    CanFrame::from_array(CanId::Standard(0), [code, node.0])
}

/// An object dictionary address.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ObjectAddress {
    pub index: u16,
    pub subindex: u8,
}

impl std::fmt::Display for ObjectAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "0x{:04X}:{}", self.index, self.subindex)
    }
}

/// The expedited download (write) of 1 to 4 bytes.
pub fn sdo_write(node: NodeId, at: ObjectAddress, value: &[u8]) -> Result<CanFrame, SdoError> {
    if value.is_empty() || value.len() > 4 {
        return Err(SdoError::NotExpedited { at, len: value.len() });
    }
    let command = 0x23 | ((4 - value.len() as u8) << 2);
    let mut data = [0u8; 8];
    data[0] = command;
    data[1..3].copy_from_slice(&at.index.to_le_bytes());
    data[3] = at.subindex;
    data[4..4 + value.len()].copy_from_slice(value);
    Ok(CanFrame::from_array(node.sdo_request(), data))
}

/// The upload (read) request.
pub fn sdo_read(node: NodeId, at: ObjectAddress) -> CanFrame {
    let [lo, hi] = at.index.to_le_bytes();
    CanFrame::from_array(node.sdo_request(), [0x40, lo, hi, at.subindex, 0, 0, 0, 0])
}

/// What an SDO server answered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SdoResponse {
    WriteDone {
        at: ObjectAddress,
    },
    /// An expedited upload; `data` holds 1 to 4 bytes (4 when the size is unstated).
    ReadDone {
        at: ObjectAddress,
        data: Vec<u8>,
    },
    Aborted {
        at: ObjectAddress,
        code: u32,
    },
}

/// Decodes `frame` if it is an SDO response of `node`; `Ok(None)` for any other frame.
pub fn parse_sdo_response(node: NodeId, frame: &CanFrame) -> Result<Option<SdoResponse>, SdoError> {
    if frame.id() != node.sdo_response() || frame.is_remote() {
        return Ok(None);
    }
    let data = frame.data();
    if data.len() != 8 {
        return Err(SdoError::Malformed { reason: "SDO response is not 8 bytes" });
    }
    let at = ObjectAddress { index: u16::from_le_bytes([data[1], data[2]]), subindex: data[3] };
    let command = data[0];
    let payload = [data[4], data[5], data[6], data[7]];
    Ok(Some(match command >> 5 {
        3 if command == 0x60 => SdoResponse::WriteDone { at },
        2 if command & 0x02 != 0 => {
            let len = if command & 0x01 != 0 { 4 - usize::from((command >> 2) & 0x03) } else { 4 };
            SdoResponse::ReadDone { at, data: payload[..len].to_vec() }
        }
        2 => return Err(SdoError::Segmented { at }),
        4 => SdoResponse::Aborted { at, code: u32::from_le_bytes(payload) },
        _ => return Err(SdoError::Malformed { reason: "unknown SDO server command" }),
    }))
}

/// The meaning of common SDO abort codes (CiA 301).
pub fn abort_meaning(code: u32) -> &'static str {
    match code {
        0x0503_0000 => "toggle bit not alternated",
        0x0504_0000 => "SDO protocol timed out",
        0x0504_0001 => "command specifier not valid",
        0x0601_0000 => "unsupported access to an object",
        0x0601_0001 => "attempt to read a write-only object",
        0x0601_0002 => "attempt to write a read-only object",
        0x0602_0000 => "object does not exist in the object dictionary",
        0x0607_0010 => "data type does not match, length of service parameter does not match",
        0x0609_0011 => "subindex does not exist",
        0x0609_0030 => "invalid value for parameter",
        0x0800_0000 => "general error",
        0x0800_0020 => "data cannot be transferred or stored to the application",
        0x0800_0022 => "data cannot be transferred or stored because of the present device state",
        _ => "unknown abort code",
    }
}

/// A CANopen exchange that failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SdoError {
    #[error("CANopen node id {id} out of range 1 to 127")]
    BadNodeId { id: u8 },
    #[error("SDO to {at}: {len} bytes cannot go expedited (1 to 4)")]
    NotExpedited { at: ObjectAddress, len: usize },
    #[error("SDO to {at} aborted with {code:#010X} ({meaning})", meaning = abort_meaning(*code))]
    Aborted { at: ObjectAddress, code: u32 },
    #[error("SDO answer for {got} where {expected} was asked")]
    WrongObject { expected: ObjectAddress, got: ObjectAddress },
    #[error("SDO read of {at} is segmented; only expedited transfers are supported")]
    Segmented { at: ObjectAddress },
    #[error("malformed SDO response: {reason}")]
    Malformed { reason: &'static str },
}

#[cfg(test)]
mod tests {
    use super::*;

    const AUTOTARE: ObjectAddress = ObjectAddress { index: 0x6139, subindex: 0 };

    fn response(node: u16, data: &[u8]) -> CanFrame {
        CanFrame::new(CanId::Standard(0x580 + node), data).unwrap()
    }

    #[test]
    fn node_ids_are_checked() {
        assert!(NodeId::new(0).is_err());
        assert!(NodeId::new(128).is_err());
        assert_eq!(NodeId::new(1).unwrap().tpdo1(), CanId::Standard(0x181));
    }

    #[test]
    fn encodes_nmt_and_sdo_requests() {
        let node = NodeId::new(5).unwrap();
        assert_eq!(nmt(NmtCommand::Start, node).to_string(), "000#0105");
        assert_eq!(nmt(NmtCommand::ResetNode, node).to_string(), "000#8105");
        let write = sdo_write(node, AUTOTARE, &0x6172_6174u32.to_le_bytes()).unwrap();
        assert_eq!(write.to_string(), "605#2339610074617261");
        let two =
            sdo_write(node, ObjectAddress { index: 0x1017, subindex: 0 }, &[0xE8, 0x03]).unwrap();
        assert_eq!(two.to_string(), "605#2B171000E8030000");
        assert!(sdo_write(node, AUTOTARE, &[0; 5]).is_err());
        assert_eq!(sdo_read(node, AUTOTARE).to_string(), "605#4039610000000000");
    }

    #[test]
    fn decodes_responses() {
        let node = NodeId::new(5).unwrap();
        let ack = response(5, &[0x60, 0x39, 0x61, 0x00, 0, 0, 0, 0]);
        assert_eq!(
            parse_sdo_response(node, &ack).unwrap(),
            Some(SdoResponse::WriteDone { at: AUTOTARE })
        );
        let read = response(5, &[0x4B, 0x32, 0x61, 0x00, 0x02, 0x00, 0, 0]);
        assert_eq!(
            parse_sdo_response(node, &read).unwrap(),
            Some(SdoResponse::ReadDone {
                at: ObjectAddress { index: 0x6132, subindex: 0 },
                data: vec![2, 0]
            })
        );
        let unsized_read = response(5, &[0x42, 0x32, 0x61, 0x00, 1, 2, 3, 4]);
        assert!(matches!(
            parse_sdo_response(node, &unsized_read).unwrap(),
            Some(SdoResponse::ReadDone { data, .. }) if data == [1, 2, 3, 4]
        ));
        let abort = response(5, &[0x80, 0x39, 0x61, 0x00, 0x00, 0x00, 0x02, 0x06]);
        assert_eq!(
            parse_sdo_response(node, &abort).unwrap(),
            Some(SdoResponse::Aborted { at: AUTOTARE, code: 0x0602_0000 })
        );
        let other_node = response(6, &[0x60, 0x39, 0x61, 0x00, 0, 0, 0, 0]);
        assert_eq!(parse_sdo_response(node, &other_node).unwrap(), None);
    }

    #[test]
    fn rejects_malformed_responses() {
        let node = NodeId::new(5).unwrap();
        assert!(parse_sdo_response(node, &response(5, &[0x60, 0x39])).is_err());
        assert!(matches!(
            parse_sdo_response(node, &response(5, &[0x41, 0x39, 0x61, 0, 9, 0, 0, 0])),
            Err(SdoError::Segmented { .. })
        ));
        assert!(parse_sdo_response(node, &response(5, &[0xE0, 0, 0, 0, 0, 0, 0, 0])).is_err());
    }
}
