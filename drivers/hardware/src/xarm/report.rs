//! Report packets of the xArm report channel (`rich` on 30002, `normal` on 30001, `real` on
//! 30003), as a pure codec.
//!
//! The stream has no framing beyond the first four bytes of each packet: a big-endian total
//! length that is the same in every packet of a stream. [`ReportDecoder`] learns it from
//! the first packet and insists on it afterwards, and checks the fields the vendor SDK
//! checks (state <= 9, mode <= 11, sensitivities 0..5), so a stream that has slipped is an
//! error instead of a plausible-looking pose. Fields past a packet's end read as defaults.

use super::params::{get_f32s, put_f32s, WirePose};

/// Which report channel, and so which packet size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReportKind {
    /// 87 bytes (135 with force-torque), port 30003.
    Real,
    /// 145 bytes, port 30001.
    Normal,
    /// 587 bytes, port 30002: what the SDK opens by default.
    Rich,
}

impl ReportKind {
    pub const ALL: [ReportKind; 3] = [ReportKind::Rich, ReportKind::Normal, ReportKind::Real];

    /// Bytes of a packet as the simulated controller sends it.
    pub fn packet_len(self) -> usize {
        match self {
            ReportKind::Real => 87,
            ReportKind::Normal => 145,
            ReportKind::Rich => 587,
        }
    }

    /// The controller's fixed TCP port (the SDK also names its Unix socket after it).
    pub fn port(self) -> u16 {
        match self {
            ReportKind::Real => 30003,
            ReportKind::Normal => 30001,
            ReportKind::Rich => 30002,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ReportKind::Real => "real",
            ReportKind::Normal => "normal",
            ReportKind::Rich => "rich",
        }
    }
}

/// Largest packet accepted: newer firmware may append fields, but a length in the
/// megabytes is garbage.
pub const MAX_PACKET_LEN: usize = 2048;
/// The legacy length the SDK treats specially; never sent by current firmware.
pub const LEGACY_LEN: usize = 233;

/// Why bytes are not a report packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    #[error("{kind} report length {found}: expected {expected}")]
    BadLength { kind: &'static str, expected: String, found: usize },
    #[error("report field {field} is {found}: expected {expected}")]
    BadField { field: &'static str, expected: &'static str, found: u8 },
}

/// Fields only the rich packet carries (a subset: what a driver and the SDK use).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RichInfo {
    pub arm_type: u8,
    pub axis: u8,
    /// Firmware version text, at most 30 bytes.
    pub version: String,
    /// TCP jerk, min acc, max acc, min speed, max speed (mm, s).
    pub tcp_limits: [f32; 5],
    /// The same for joints (rad, s).
    pub joint_limits: [f32; 5],
    pub temperatures_c: [i8; 7],
    /// TCP speed then 7 joint speeds.
    pub speeds: [f32; 8],
    pub counter: u32,
    pub world_offset: [f32; 6],
    pub is_simulation: bool,
    /// Orientation as axis-angle (rad).
    pub orientation_aa: [f32; 3],
}

/// One report packet.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Report {
    /// Low nibble of byte 4: 1 moving, 2 ready, 3 paused, 4 stopped.
    pub state: u8,
    /// High nibble of byte 4.
    pub mode: u8,
    pub cmd_count: u16,
    pub joints_rad: [f32; 7],
    pub tcp_pose: WirePose,
    pub torques: [f32; 7],
    /// Bit per axis: brake released.
    pub brake_bits: u8,
    /// Bit per axis: motor enabled.
    pub enable_bits: u8,
    pub error_code: u8,
    pub warning_code: u8,
    pub tcp_offset: [f32; 6],
    /// Mass (kg) then centre of mass (mm).
    pub payload: [f32; 4],
    pub collision_sensitivity: u8,
    pub teach_sensitivity: u8,
    pub gravity: [f32; 3],
    /// Present when the packet is a rich one.
    pub rich: Option<RichInfo>,
}

fn arr<const N: usize>(v: Vec<f32>) -> [f32; N] {
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(v) {
        *o = x;
    }
    out
}

/// Reads `n` floats at `at` if the packet is long enough, else zeros.
fn floats<const N: usize>(p: &[u8], at: usize) -> [f32; N] {
    if p.len() < at + 4 * N {
        return [0.0; N];
    }
    get_f32s(0, &p[at..], N).map(arr).unwrap_or([0.0; N])
}

impl Report {
    /// Whether every one of `axis` axes is enabled with its brake released and the state
    /// is not stopped: the SDK's "ready" test.
    pub fn is_ready(&self, axis: u8) -> bool {
        let mask = if axis >= 8 { 0xFF } else { (1u8 << axis) - 1 };
        self.brake_bits & mask == mask && self.enable_bits & mask == mask && self.state < 4
    }

    /// Encodes as a packet of `kind`.
    pub fn encode(&self, kind: ReportKind) -> Vec<u8> {
        let len = kind.packet_len();
        let mut p = Vec::with_capacity(len);
        p.extend_from_slice(&(len as u32).to_be_bytes());
        p.push((self.state & 0x0F) | (self.mode << 4));
        p.extend_from_slice(&self.cmd_count.to_be_bytes());
        put_f32s(&mut p, &self.joints_rad);
        put_f32s(&mut p, &self.tcp_pose.0);
        put_f32s(&mut p, &self.torques);
        if kind == ReportKind::Real {
            return p;
        }
        p.extend_from_slice(&[
            self.brake_bits,
            self.enable_bits,
            self.error_code,
            self.warning_code,
        ]);
        put_f32s(&mut p, &self.tcp_offset);
        put_f32s(&mut p, &self.payload);
        p.extend_from_slice(&[self.collision_sensitivity, self.teach_sensitivity]);
        put_f32s(&mut p, &self.gravity);
        if kind == ReportKind::Normal {
            return p;
        }
        let rich = self.rich.clone().unwrap_or_default();
        p.extend_from_slice(&[rich.arm_type, rich.axis, 0, 0, 0, 0]);
        let mut version = [0u8; 30];
        for (slot, b) in version.iter_mut().zip(rich.version.bytes()) {
            *slot = b;
        }
        p.extend_from_slice(&version);
        put_f32s(&mut p, &rich.tcp_limits);
        put_f32s(&mut p, &rich.joint_limits);
        put_f32s(&mut p, &[0.0, 0.0]); // rotation jerk, max rotation acc
        p.extend_from_slice(&[0u8; 16]); // servo status/code pairs: all clear
        p.extend(rich.temperatures_c.iter().map(|t| *t as u8));
        put_f32s(&mut p, &rich.speeds);
        p.extend_from_slice(&rich.counter.to_be_bytes());
        put_f32s(&mut p, &rich.world_offset);
        p.extend_from_slice(&[0, 0]); // GPIO reset enables
        p.push(u8::from(rich.is_simulation));
        p.resize(482, 0); // collision tool, voltages, currents, GPIO, force-torque
        put_f32s(&mut p, &rich.orientation_aa);
        p.resize(len, 0); // reduced mode, fences, monitor device: all off
        p
    }
}

/// Decodes a stream of report packets of one kind, one packet at a time.
#[derive(Debug, Clone)]
pub struct ReportDecoder {
    kind: ReportKind,
    /// Learned from the first packet.
    packet_len: Option<usize>,
}

impl ReportDecoder {
    pub fn new(kind: ReportKind) -> Self {
        ReportDecoder { kind, packet_len: None }
    }

    pub fn kind(&self) -> ReportKind {
        self.kind
    }

    fn min_len(&self) -> usize {
        self.kind.packet_len()
    }

    /// Decodes one packet from the front of `buf`; `Ok(None)` until it is all there.
    /// Returns the report and the bytes used.
    pub fn decode(&mut self, buf: &[u8]) -> Result<Option<(Report, usize)>, ReportError> {
        if buf.len() < 4 {
            return Ok(None);
        }
        let found = u32::from_be_bytes([buf[0], buf[1], buf[2], buf[3]]) as usize;
        self.check_len(found)?;
        if buf.len() < found {
            return Ok(None);
        }
        let report = parse(&buf[..found], self.kind)?;
        self.packet_len = Some(found);
        Ok(Some((report, found)))
    }

    fn check_len(&self, found: usize) -> Result<(), ReportError> {
        let kind = self.kind.name();
        if let Some(expected) = self.packet_len {
            if found != expected {
                return Err(ReportError::BadLength {
                    kind,
                    expected: format!("{expected}, as in the first packet"),
                    found,
                });
            }
        }
        if found == LEGACY_LEN || found < self.min_len() || found > MAX_PACKET_LEN {
            return Err(ReportError::BadLength {
                kind,
                expected: format!("{} to {MAX_PACKET_LEN}, not {LEGACY_LEN}", self.min_len()),
                found,
            });
        }
        Ok(())
    }
}

fn check(
    field: &'static str,
    found: u8,
    max: u8,
    expected: &'static str,
) -> Result<(), ReportError> {
    if found > max {
        return Err(ReportError::BadField { field, expected, found });
    }
    Ok(())
}

/// Parses a whole packet whose length has been checked against `kind`.
fn parse(p: &[u8], kind: ReportKind) -> Result<Report, ReportError> {
    let state = p[4] & 0x0F;
    let mode = p[4] >> 4;
    check("state", state, 9, "0 to 9")?;
    check("mode", mode, 11, "0 to 11")?;
    let mut r = Report {
        state,
        mode,
        cmd_count: u16::from_be_bytes([p[5], p[6]]),
        joints_rad: floats(p, 7),
        tcp_pose: WirePose(floats(p, 35)),
        torques: floats(p, 59),
        ..Report::default()
    };
    if kind == ReportKind::Real {
        return Ok(r);
    }
    r.brake_bits = p[87];
    r.enable_bits = p[88];
    r.error_code = p[89];
    r.warning_code = p[90];
    r.tcp_offset = floats(p, 91);
    r.payload = floats(p, 115);
    r.collision_sensitivity = p[131];
    r.teach_sensitivity = p[132];
    check("collision sensitivity", r.collision_sensitivity, 5, "0 to 5")?;
    check("teach sensitivity", r.teach_sensitivity, 5, "0 to 5")?;
    r.gravity = floats(p, 133);
    if kind == ReportKind::Normal {
        return Ok(r);
    }
    let version_end = p[151..181].iter().position(|&b| b == 0).unwrap_or(30);
    let mut temperatures_c = [0i8; 7];
    for (t, b) in temperatures_c.iter_mut().zip(&p[245..252]) {
        *t = *b as i8;
    }
    r.rich = Some(RichInfo {
        arm_type: p[145],
        axis: p[146],
        version: String::from_utf8_lossy(&p[151..151 + version_end]).into_owned(),
        tcp_limits: floats(p, 181),
        joint_limits: floats(p, 201),
        temperatures_c,
        speeds: floats(p, 252),
        counter: u32::from_be_bytes([p[284], p[285], p[286], p[287]]),
        world_offset: floats(p, 288),
        is_simulation: p[314] != 0,
        orientation_aa: floats(p, 482),
    });
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Report {
        Report {
            state: 2,
            mode: 1,
            cmd_count: 3,
            joints_rad: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.0],
            tcp_pose: WirePose([300.0, 0.0, 200.0, 3.0, 0.0, 0.0]),
            brake_bits: 0x3F,
            enable_bits: 0x3F,
            collision_sensitivity: 3,
            teach_sensitivity: 3,
            gravity: [0.0, 0.0, -1.0],
            rich: Some(RichInfo {
                arm_type: 3,
                axis: 6,
                version: "v2.5.0".into(),
                counter: 7,
                is_simulation: true,
                temperatures_c: [-5, 30, 30, 30, 30, 30, 0],
                ..RichInfo::default()
            }),
            ..Report::default()
        }
    }

    #[test]
    fn packets_have_their_lengths_and_header() {
        for kind in ReportKind::ALL {
            let bytes = sample().encode(kind);
            assert_eq!(bytes.len(), kind.packet_len(), "{kind:?}");
            assert_eq!(&bytes[..4], &(kind.packet_len() as u32).to_be_bytes());
            assert_eq!(bytes[4], 0x12); // mode 1 high nibble, state 2 low
            assert_eq!(&bytes[5..7], &[0, 3]);
        }
        let rich = sample().encode(ReportKind::Rich);
        assert_eq!(&rich[87..91], &[0x3F, 0x3F, 0, 0]);
        assert_eq!(&rich[145..147], &[3, 6]);
        assert_eq!(&rich[151..157], b"v2.5.0");
        assert_eq!(rich[314], 1);
        assert_eq!(&rich[284..288], &[0, 0, 0, 7]);
        // x of the pose at 35, little-endian f32 300.0
        assert_eq!(&rich[35..39], &300.0f32.to_le_bytes());
    }

    #[test]
    fn round_trip_per_kind() {
        let full = sample();
        let mut dec = ReportDecoder::new(ReportKind::Rich);
        let bytes = full.encode(ReportKind::Rich);
        assert_eq!(dec.decode(&bytes).unwrap(), Some((full.clone(), 587)));
        let mut dec = ReportDecoder::new(ReportKind::Real);
        let (real, used) = dec.decode(&full.encode(ReportKind::Real)).unwrap().unwrap();
        assert_eq!((real.tcp_pose, real.state, used), (full.tcp_pose, 2, 87));
        assert_eq!(real.enable_bits, 0); // not in a real packet
        let mut dec = ReportDecoder::new(ReportKind::Normal);
        let (normal, _) = dec.decode(&full.encode(ReportKind::Normal)).unwrap().unwrap();
        assert_eq!((normal.brake_bits, normal.rich), (0x3F, None));
    }

    #[test]
    fn partial_packets_wait_and_one_packet_is_consumed() {
        let one = sample().encode(ReportKind::Normal);
        let mut two = one.clone();
        two.extend_from_slice(&one);
        let mut dec = ReportDecoder::new(ReportKind::Normal);
        for cut in [0, 3, 4, 100, 144] {
            assert_eq!(dec.decode(&one[..cut]), Ok(None), "cut at {cut}");
        }
        let (_, used) = dec.decode(&two).unwrap().unwrap();
        assert_eq!(used, 145);
        assert!(dec.decode(&two[used..]).unwrap().is_some());
    }

    #[test]
    fn wrong_lengths_are_errors() {
        let mut dec = ReportDecoder::new(ReportKind::Rich);
        let err = dec.decode(&[0, 0, 0, 145]).unwrap_err();
        assert_eq!(err.to_string(), "rich report length 145: expected 587 to 2048, not 233");
        assert!(dec.decode(&[0, 0, 0, 233]).is_err());
        assert!(dec.decode(&[0x7F, 0, 0, 0]).is_err());
        // Once learned, the length may not change.
        let mut dec = ReportDecoder::new(ReportKind::Real);
        dec.decode(&sample().encode(ReportKind::Real)).unwrap();
        let err = dec.decode(&[0, 0, 0, 135]).unwrap_err();
        assert!(err.to_string().contains("87, as in the first packet"), "{err}");
    }

    #[test]
    fn out_of_range_fields_are_errors() {
        let mut bytes = sample().encode(ReportKind::Normal);
        bytes[131] = 6;
        let err = ReportDecoder::new(ReportKind::Normal).decode(&bytes).unwrap_err();
        assert_eq!(
            err,
            ReportError::BadField { field: "collision sensitivity", expected: "0 to 5", found: 6 }
        );
        let mut bytes = sample().encode(ReportKind::Real);
        bytes[4] = 0xC2; // mode 12
        assert!(ReportDecoder::new(ReportKind::Real).decode(&bytes).is_err());
        bytes[4] = 0x0A; // state 10
        assert!(ReportDecoder::new(ReportKind::Real).decode(&bytes).is_err());
    }

    #[test]
    fn readiness_needs_all_axes_and_a_running_state() {
        let mut r = sample();
        assert!(r.is_ready(6));
        assert!(!r.is_ready(7));
        r.state = 4;
        assert!(!r.is_ready(6));
    }
}
