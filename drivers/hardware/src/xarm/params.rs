//! Payloads of the command-channel registers: the parameter bytes of requests and the data
//! bytes of replies, as pure codecs shared by the client and the simulated controller.
//!
//! Floats are IEEE-754 f32 little-endian (the rest of the frame is big-endian). On the wire
//! lengths are millimetres and angles radians; [`WirePose`] converts to and from [`Pose`],
//! which carries degrees.

use super::codes::reg;
use super::frame::FrameError;
use quama_station::pose::Pose;

/// Appends `values` as little-endian f32.
pub fn put_f32s(out: &mut Vec<u8>, values: &[f32]) {
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Reads `n` little-endian f32 from the front of `data`, which must hold at least that many.
pub fn get_f32s(reg: u8, data: &[u8], n: usize) -> Result<Vec<f32>, FrameError> {
    if data.len() < 4 * n {
        return Err(FrameError::DataLength {
            reg,
            expected: format!("at least {}", 4 * n),
            found: data.len(),
        });
    }
    Ok(data[..4 * n]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// A TCP pose as the wire carries it: x, y, z in mm, roll, pitch, yaw in radians.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WirePose(pub [f32; 6]);

impl WirePose {
    pub fn from_pose(pose: &Pose) -> Self {
        let a = pose.to_array();
        WirePose([
            a[0] as f32,
            a[1] as f32,
            a[2] as f32,
            a[3].to_radians() as f32,
            a[4].to_radians() as f32,
            a[5].to_radians() as f32,
        ])
    }

    pub fn to_pose(&self) -> Pose {
        let v = self.0.map(f64::from);
        Pose::new(v[0], v[1], v[2], v[3].to_degrees(), v[4].to_degrees(), v[5].to_degrees())
    }

    pub fn decode(reg: u8, data: &[u8]) -> Result<Self, FrameError> {
        let v = get_f32s(reg, data, 6)?;
        Ok(WirePose([v[0], v[1], v[2], v[3], v[4], v[5]]))
    }
}

/// Parameters of move line (register 21) as firmware 1.11.100 and later take them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveLine {
    /// Target; an axis given as +inf keeps its present value (firmware 2.4.101+).
    pub pose: WirePose,
    pub speed_mm_s: f32,
    pub acc_mm_s2: f32,
    pub mvtime_s: f32,
    /// Blend radius; negative for a straight move that stops at the target.
    pub radius_mm: f32,
    /// 0 base frame, 1 tool frame.
    pub coord: u8,
    pub is_axis_angle: bool,
    pub only_check: u8,
}

impl MoveLine {
    /// A straight move in the base frame.
    pub fn to(pose: WirePose, speed_mm_s: f32, acc_mm_s2: f32) -> Self {
        MoveLine {
            pose,
            speed_mm_s,
            acc_mm_s2,
            mvtime_s: 0.0,
            radius_mm: -1.0,
            coord: 0,
            is_axis_angle: false,
            only_check: 0,
        }
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(43);
        put_f32s(&mut out, &self.pose.0);
        put_f32s(&mut out, &[self.speed_mm_s, self.acc_mm_s2, self.mvtime_s, self.radius_mm]);
        out.extend_from_slice(&[self.coord, u8::from(self.is_axis_angle), self.only_check]);
        out
    }

    /// Accepts every layout the SDK sends: 9 floats (before 1.11.100, optionally with an
    /// only-check byte or two), and 10 floats plus 3 or 4 bytes.
    pub fn decode(params: &[u8]) -> Result<Self, FrameError> {
        let bad = |what: String| FrameError::BadParameters { reg: reg::MOVE_LINE, what };
        let (floats, bytes): (usize, &[u8]) = match params.len() {
            36..=38 => (9, &params[36..]),
            43 | 44 => (10, &params[40..]),
            n => return Err(bad(format!("expected 36 to 38, 43 or 44 bytes, got {n}"))),
        };
        let v = get_f32s(reg::MOVE_LINE, params, floats)?;
        let (coord, is_axis_angle, only_check) = if floats == 10 {
            (bytes[0], bytes[1] != 0, bytes[2])
        } else {
            (0, false, bytes.first().copied().unwrap_or(0))
        };
        Ok(MoveLine {
            pose: WirePose([v[0], v[1], v[2], v[3], v[4], v[5]]),
            speed_mm_s: v[6],
            acc_mm_s2: v[7],
            mvtime_s: v[8],
            radius_mm: if floats == 10 { v[9] } else { -1.0 },
            coord,
            is_axis_angle,
            only_check,
        })
    }
}

/// Parameters of servo Cartesian (register 30, mode 1): a target that replaces the last.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoCartesian {
    pub pose: WirePose,
    pub speed_mm_s: f32,
    pub acc_mm_s2: f32,
    /// Target relative to the tool frame instead of the base frame.
    pub tool_frame: bool,
}

impl ServoCartesian {
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(36);
        put_f32s(&mut out, &self.pose.0);
        let flag = if self.tool_frame { 1.0 } else { 0.0 };
        put_f32s(&mut out, &[self.speed_mm_s, self.acc_mm_s2, flag]);
        out
    }

    pub fn decode(params: &[u8]) -> Result<Self, FrameError> {
        if params.len() != 36 {
            return Err(FrameError::BadParameters {
                reg: reg::SERVO_CARTESIAN,
                what: format!("expected 36 bytes (9 x f32), got {}", params.len()),
            });
        }
        let v = get_f32s(reg::SERVO_CARTESIAN, params, 9)?;
        Ok(ServoCartesian {
            pose: WirePose([v[0], v[1], v[2], v[3], v[4], v[5]]),
            speed_mm_s: v[6],
            acc_mm_s2: v[7],
            tool_frame: v[8] != 0.0,
        })
    }
}

/// The version string: `axis,type,robotSN,boxSN,vX.Y.Z`, NUL-terminated on the wire.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VersionInfo {
    pub axis: u8,
    pub arm_type: u8,
    pub robot_sn: String,
    pub box_sn: String,
    pub firmware: (u16, u16, u16),
}

impl VersionInfo {
    pub fn text(&self) -> String {
        let (a, b, c) = self.firmware;
        format!("{},{},{},{},v{a}.{b}.{c}", self.axis, self.arm_type, self.robot_sn, self.box_sn)
    }

    pub fn encode(&self) -> Vec<u8> {
        let mut out = self.text().into_bytes();
        out.push(0);
        out
    }

    /// Parses reply data of register 1 (everything after the first NUL is ignored).
    pub fn decode(data: &[u8]) -> Result<Self, FrameError> {
        let bad = |what: String| FrameError::BadParameters { reg: reg::GET_VERSION, what };
        let end = data.iter().position(|&b| b == 0).unwrap_or(data.len());
        let text = std::str::from_utf8(&data[..end])
            .map_err(|_| bad("version string is not ASCII".into()))?;
        let fields: Vec<&str> = text.split(',').collect();
        let [axis, arm_type, robot_sn, box_sn, firmware] = fields.as_slice() else {
            return Err(bad(format!("expected axis,type,robotSN,boxSN,vX.Y.Z, got {text:?}")));
        };
        let number = |s: &str, what: &str| {
            s.trim().parse::<u16>().map_err(|_| bad(format!("{what} {s:?} in {text:?}")))
        };
        let digits = firmware.trim().trim_start_matches(['v', 'V']);
        let parts: Vec<&str> = digits.split('.').collect();
        let [major, minor, patch] = parts.as_slice() else {
            return Err(bad(format!("firmware {firmware:?}: expected vX.Y.Z")));
        };
        Ok(VersionInfo {
            axis: u8::try_from(number(axis, "axis count")?)
                .map_err(|_| bad(format!("axis count {axis:?}")))?,
            arm_type: u8::try_from(number(arm_type, "arm type")?)
                .map_err(|_| bad(format!("arm type {arm_type:?}")))?,
            robot_sn: robot_sn.trim().to_string(),
            box_sn: box_sn.trim().to_string(),
            firmware: (
                number(major, "firmware major")?,
                number(minor, "firmware minor")?,
                number(patch, "firmware patch")?,
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_are_little_endian() {
        let mut out = Vec::new();
        put_f32s(&mut out, &[1.0, f32::INFINITY]);
        assert_eq!(out, [0x00, 0x00, 0x80, 0x3F, 0x00, 0x00, 0x80, 0x7F]);
        assert_eq!(get_f32s(41, &out, 2).unwrap(), vec![1.0, f32::INFINITY]);
        let err = get_f32s(41, &out, 3).unwrap_err();
        assert_eq!(err.to_string(), "reply to register 41: expected at least 12 data bytes, got 8");
    }

    #[test]
    fn wire_pose_converts_degrees_to_radians() {
        let pose = Pose::new(300.0, -20.0, 150.0, 180.0, 0.0, 90.0);
        let wire = WirePose::from_pose(&pose);
        assert!((wire.0[3] - std::f32::consts::PI).abs() < 1e-6);
        assert!((wire.0[5] - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        let (lin, ang) = wire.to_pose().distance(&pose);
        assert!(lin < 1e-4 && ang < 1e-4);
    }

    #[test]
    fn move_line_layouts() {
        let ml = MoveLine::to(WirePose([1.0, 2.0, 3.0, 0.0, 0.0, 0.0]), 100.0, 2000.0);
        let bytes = ml.encode();
        assert_eq!(bytes.len(), 43);
        assert_eq!(&bytes[36..], &[0x00, 0x00, 0x80, 0xBF, 0, 0, 0]); // radius -1.0
        assert_eq!(MoveLine::decode(&bytes).unwrap(), ml);
        // Old firmware layout: 9 floats, no radius.
        let old = MoveLine::decode(&bytes[..36]).unwrap();
        assert_eq!((old.radius_mm, old.speed_mm_s), (-1.0, 100.0));
        let err = MoveLine::decode(&bytes[..40]).unwrap_err();
        assert!(err.to_string().contains("got 40"), "{err}");
    }

    #[test]
    fn servo_cartesian_is_nine_floats() {
        let sc = ServoCartesian {
            pose: WirePose([1.0; 6]),
            speed_mm_s: 50.0,
            acc_mm_s2: 500.0,
            tool_frame: true,
        };
        let bytes = sc.encode();
        assert_eq!(&bytes[32..], &[0x00, 0x00, 0x80, 0x3F]);
        assert_eq!(ServoCartesian::decode(&bytes).unwrap(), sc);
        assert!(ServoCartesian::decode(&bytes[..35]).is_err());
    }

    #[test]
    fn version_string_with_nul() {
        let data = b"6,3,XS1303AB,XC1303CD,v2.5.1\0garbage";
        let v = VersionInfo::decode(data).unwrap();
        assert_eq!((v.axis, v.arm_type, v.firmware), (6, 3, (2, 5, 1)));
        assert_eq!(v.robot_sn, "XS1303AB");
        assert_eq!(VersionInfo::decode(&v.encode()).unwrap(), v);
        assert!(v.encode().ends_with(b"v2.5.1\0"));
        let err = VersionInfo::decode(b"6,3,v2.5.1\0").unwrap_err();
        assert!(err.to_string().contains("expected axis,type"), "{err}");
        assert!(VersionInfo::decode(b"6,3,a,b,v2.x.1").is_err());
    }
}
