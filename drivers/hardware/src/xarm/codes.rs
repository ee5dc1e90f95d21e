//! The numbers of the xArm protocol: registers, reply status bits, controller states and
//! modes, and the controller's error and warning codes with what they mean.
//!
//! Kept apart from the codecs so that the client, the simulated controller and error
//! messages share one table; meanings follow the vendor SDK's code tables (`x_code.py` of
//! `xarm-python-sdk` 1.18.4).

/// Command-channel registers (the byte after the length in a request).
pub mod reg {
    pub const GET_VERSION: u8 = 1;
    pub const GET_ROBOT_SN: u8 = 2;
    pub const SYSTEM_CONTROL: u8 = 10;
    pub const MOTION_ENABLE: u8 = 11;
    pub const SET_STATE: u8 = 12;
    pub const GET_STATE: u8 = 13;
    pub const GET_CMD_COUNT: u8 = 14;
    pub const GET_ERROR_WARNING: u8 = 15;
    pub const CLEAN_ERROR: u8 = 16;
    pub const CLEAN_WARNING: u8 = 17;
    pub const SET_MODE: u8 = 19;
    pub const MOVE_LINE: u8 = 21;
    pub const MOVE_JOINTS: u8 = 23;
    pub const MOVE_HOME: u8 = 25;
    pub const SERVO_JOINTS: u8 = 29;
    pub const SERVO_CARTESIAN: u8 = 30;
    pub const GET_TCP_POSE: u8 = 41;
    pub const GET_JOINT_ANGLES: u8 = 42;
    pub const GET_TCP_POSE_AA: u8 = 91;
    pub const SET_FEEDBACK_TYPE: u8 = 254;
    /// Byte 6 of a motion feedback push (not a register one can request).
    pub const FEEDBACK_PUSH: u8 = 0xFF;
}

/// A register's name, for messages.
pub fn reg_name(r: u8) -> &'static str {
    match r {
        reg::GET_VERSION => "get version",
        reg::GET_ROBOT_SN => "get serial numbers",
        reg::SYSTEM_CONTROL => "system control",
        reg::MOTION_ENABLE => "motion enable",
        reg::SET_STATE => "set state",
        reg::GET_STATE => "get state",
        reg::GET_CMD_COUNT => "get command count",
        reg::GET_ERROR_WARNING => "get error and warning",
        reg::CLEAN_ERROR => "clean error",
        reg::CLEAN_WARNING => "clean warning",
        reg::SET_MODE => "set mode",
        reg::MOVE_LINE => "move line",
        reg::MOVE_JOINTS => "move joints",
        reg::MOVE_HOME => "go home",
        reg::SERVO_JOINTS => "servo joints",
        reg::SERVO_CARTESIAN => "servo cartesian",
        reg::GET_TCP_POSE => "get TCP pose",
        reg::GET_JOINT_ANGLES => "get joint angles",
        reg::GET_TCP_POSE_AA => "get TCP pose (axis-angle)",
        reg::SET_FEEDBACK_TYPE => "set feedback type",
        _ => "other register",
    }
}

/// Protocol identifiers (bytes 2..4 of a frame).
pub mod pid {
    pub const HEARTBEAT: u16 = 1;
    /// What the SDK sends first.
    pub const PRIVATE: u16 = 2;
    /// What the SDK switches to once its report thread runs (firmware 1.8.6 or later).
    pub const PRIVATE_V3: u16 = 3;
}

/// Servo id that addresses all axes in a motion-enable request.
pub const ALL_SERVOS: u8 = 8;

/// Bits of the status byte of a reply.
pub mod status {
    /// An error is present (query it with register 15).
    pub const ERROR: u8 = 0x40;
    /// A warning is present.
    pub const WARNING: u8 = 0x20;
    /// The arm is not ready to move (disabled, stopped or in error).
    pub const NOT_READY: u8 = 0x10;
    /// The command was invalid or failed.
    pub const INVALID: u8 = 0x08;
}

/// Controller state as get-state and the report stream give it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmState {
    /// 0 is what set-state 0 asks for; the controller itself reports 1 or 2.
    Starting,
    Moving,
    /// Idle and ready to move.
    Ready,
    Paused,
    Stopped,
    /// 5: stopped with motors not ready (seen after errors).
    NotReady,
    Other(u8),
}

impl ArmState {
    pub fn from_code(code: u8) -> Self {
        match code {
            0 => ArmState::Starting,
            1 => ArmState::Moving,
            2 => ArmState::Ready,
            3 => ArmState::Paused,
            4 => ArmState::Stopped,
            5 => ArmState::NotReady,
            other => ArmState::Other(other),
        }
    }

    pub fn code(self) -> u8 {
        match self {
            ArmState::Starting => 0,
            ArmState::Moving => 1,
            ArmState::Ready => 2,
            ArmState::Paused => 3,
            ArmState::Stopped => 4,
            ArmState::NotReady => 5,
            ArmState::Other(c) => c,
        }
    }
}

/// Values of set-state (register 12).
pub mod set_state {
    pub const START: u8 = 0;
    pub const PAUSE: u8 = 3;
    pub const STOP: u8 = 4;
    pub const DECELERATE_STOP: u8 = 6;
}

/// Motion modes (register 19).
pub mod mode {
    /// Planned moves (move line and friends), queued.
    pub const POSITION: u8 = 0;
    /// Servo streaming: each target replaces the last, no queue.
    pub const SERVO: u8 = 1;
    /// Online Cartesian planning: each move line replans from where the arm is.
    pub const ONLINE_CARTESIAN: u8 = 7;
}

/// Feedback-type bits (register 254).
pub mod feedback {
    pub const MOTION_START: u8 = 1;
    pub const MOTION_FINISH: u8 = 2;
    pub const TRIGGER: u8 = 4;
}

/// What a controller error code means.
pub fn error_meaning(code: u8) -> &'static str {
    match code {
        0 => "no error",
        1 => "emergency stop button on the controller pushed",
        2 => "emergency stop input of the control box triggered",
        3 => "emergency stop button of the three-state switch pressed",
        10 => "servo motor error",
        11..=17 => servo_error_meaning(code),
        18 => "force-torque sensor communication error",
        19 => "end effector communication error",
        21 => "kinematics error (no inverse kinematics solution)",
        22 => "self-collision",
        23 => "joint angle beyond its limit",
        24 => "speed beyond its limit",
        25 => "planning error",
        26 => "real-time Linux error",
        27 => "command reply error",
        28 => "end module communication error",
        30 => "feedback speed beyond its limit",
        31 => "collision: abnormal joint current",
        32 => "three-point circle could not be computed",
        33 => "controller GPIO error",
        34 => "recording timed out",
        35 => "safety boundary reached",
        36 => "too many delayed commands",
        37 => "abnormal movement in manual mode",
        38 => "abnormal joint angle",
        39 => "power board master/slave communication error",
        40 => "no error-free joint trajectory",
        41 => "friction file invalid",
        42 => "calibration file invalid",
        50..=53 => "six-axis force-torque sensor error",
        60 => "linear speed beyond its limit in servo-joint mode",
        110 => "arm base board communication error",
        111 => "control box RS-485 device communication error",
        _ => "unknown controller error",
    }
}

fn servo_error_meaning(code: u8) -> &'static str {
    match code {
        11 => "servo motor 1 error",
        12 => "servo motor 2 error",
        13 => "servo motor 3 error",
        14 => "servo motor 4 error",
        15 => "servo motor 5 error",
        16 => "servo motor 6 error",
        _ => "servo motor 7 error",
    }
}

/// What a controller warning code means.
pub fn warning_meaning(code: u8) -> &'static str {
    match code {
        0 => "no warning",
        11 => "controller command cache full",
        12 => "bad command parameter",
        13 => "unknown command",
        14 => "command parameters have no solution",
        15 => "Modbus command cache full",
        _ => "unknown controller warning",
    }
}

/// Error codes the simulated controller raises itself.
pub mod error_code {
    pub const SAFETY_BOUNDARY: u8 = 35;
}

/// Warning codes the simulated controller raises itself.
pub mod warning_code {
    pub const CACHE_FULL: u8 = 11;
    pub const BAD_PARAMETER: u8 = 12;
    pub const UNKNOWN_COMMAND: u8 = 13;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_codes_round_trip() {
        for code in 0..=12u8 {
            assert_eq!(ArmState::from_code(code).code(), code);
        }
        assert_eq!(ArmState::from_code(2), ArmState::Ready);
    }

    #[test]
    fn meanings_name_the_fault() {
        assert!(error_meaning(35).contains("boundary"));
        assert!(error_meaning(13).contains("motor 3"));
        assert!(error_meaning(31).contains("collision"));
        assert!(warning_meaning(11).contains("cache"));
        assert!(error_meaning(200).contains("unknown"));
    }
}
