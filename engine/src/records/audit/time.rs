//! [`AuditTime`]: the UTC instant a record was written, passed in by the caller.
//!
//! The engine never reads the wall clock (simulation and replay must be deterministic); the
//! binary reads it and hands the instant in. Records store it as a fixed-width RFC 3339 UTC
//! string with milliseconds (`2026-12-13T03:58:17.123Z`) so that an auditor can read the
//! file without tools; the conversion is done here, without a calendar crate, for the
//! proleptic Gregorian calendar (the civil-from-days algorithm of H. Hinnant).

use std::fmt;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A UTC instant with millisecond resolution, as milliseconds since the Unix epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct AuditTime {
    unix_ms: i64,
}

/// Years outside 0000..=9999 cannot be written in the fixed format.
const MIN_UNIX_MS: i64 = -62_167_219_200_000; // 0000-01-01T00:00:00.000Z
const MAX_UNIX_MS: i64 = 253_402_300_799_999; // 9999-12-31T23:59:59.999Z

impl AuditTime {
    /// The instant `unix_ms` milliseconds after 1970-01-01T00:00:00Z, clamped to the years
    /// 0000 to 9999 that the record format can hold.
    pub fn from_unix_ms(unix_ms: i64) -> Self {
        AuditTime { unix_ms: unix_ms.clamp(MIN_UNIX_MS, MAX_UNIX_MS) }
    }

    /// Converts a [`std::time::SystemTime`] that the caller read (the engine never reads it).
    pub fn from_system_time(time: std::time::SystemTime) -> Self {
        let ms = match time.duration_since(std::time::UNIX_EPOCH) {
            Ok(after) => i64::try_from(after.as_millis()).unwrap_or(i64::MAX),
            Err(before) => -i64::try_from(before.duration().as_millis()).unwrap_or(i64::MAX),
        };
        AuditTime::from_unix_ms(ms)
    }

    /// `YYYYMMDDTHHMMSSZ`, for file and run names.
    pub fn compact(&self) -> String {
        let full = self.to_string();
        let digits: String = full[..19].chars().filter(|c| *c != '-' && *c != ':').collect();
        format!("{digits}Z")
    }

    pub fn unix_ms(&self) -> i64 {
        self.unix_ms
    }

    /// Seconds from `earlier` to `self`.
    pub fn seconds_since(&self, earlier: AuditTime) -> f64 {
        (self.unix_ms - earlier.unix_ms) as f64 / 1000.0
    }

    /// Parses exactly the format [`fmt::Display`] writes: `YYYY-MM-DDTHH:MM:SS.mmmZ`.
    pub fn parse(text: &str) -> Option<AuditTime> {
        let b = text.as_bytes();
        if b.len() != 24 {
            return None;
        }
        let seps =
            [(4, b'-'), (7, b'-'), (10, b'T'), (13, b':'), (16, b':'), (19, b'.'), (23, b'Z')];
        if seps.iter().any(|&(i, c)| b[i] != c) {
            return None;
        }
        let num = |from: usize, to: usize| -> Option<i64> {
            let digits = &b[from..to];
            if !digits.iter().all(u8::is_ascii_digit) {
                return None;
            }
            digits.iter().try_fold(0i64, |acc, d| Some(acc * 10 + i64::from(d - b'0')))
        };
        let (year, month, day) = (num(0, 4)?, num(5, 7)?, num(8, 10)?);
        let (hour, minute, second, milli) =
            (num(11, 13)?, num(14, 16)?, num(17, 19)?, num(20, 23)?);
        if !(1..=12).contains(&month)
            || day < 1
            || day > days_in_month(year, month)
            || hour > 23
            || minute > 59
            || second > 59
        {
            return None;
        }
        let days = days_from_civil(year, month, day);
        let ms = ((days * 24 + hour) * 60 + minute) * 60_000 + second * 1000 + milli;
        Some(AuditTime { unix_ms: ms })
    }
}

impl fmt::Display for AuditTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let days = self.unix_ms.div_euclid(86_400_000);
        let ms_of_day = self.unix_ms.rem_euclid(86_400_000);
        let (year, month, day) = civil_from_days(days);
        let (hour, rest) = (ms_of_day / 3_600_000, ms_of_day % 3_600_000);
        let (minute, rest) = (rest / 60_000, rest % 60_000);
        let (second, milli) = (rest / 1000, rest % 1000);
        write!(f, "{year:04}-{month:02}-{day:02}T{hour:02}:{minute:02}:{second:02}.{milli:03}Z")
    }
}

impl Serialize for AuditTime {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for AuditTime {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let text = String::deserialize(deserializer)?;
        AuditTime::parse(&text).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "invalid time '{text}', expected YYYY-MM-DDTHH:MM:SS.mmmZ"
            ))
        })
    }
}

fn is_leap(year: i64) -> bool {
    (year % 4 == 0 && year % 100 != 0) || year % 400 == 0
}

fn days_in_month(year: i64, month: i64) -> i64 {
    match month {
        2 if is_leap(year) => 29,
        2 => 28,
        4 | 6 | 9 | 11 => 30,
        _ => 31,
    }
}

/// Days since 1970-01-01 of a proleptic Gregorian date.
fn days_from_civil(year: i64, month: i64, day: i64) -> i64 {
    let y = if month <= 2 { year - 1 } else { year };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (month + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The date of a day count since 1970-01-01 (inverse of [`days_from_civil`]).
fn civil_from_days(days: i64) -> (i64, i64, i64) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_known_instants() {
        assert_eq!(AuditTime::from_unix_ms(0).to_string(), "1970-01-01T00:00:00.000Z");
        // 2000-02-29 (a leap day of a century leap year) 12:34:56.789 UTC.
        assert_eq!(
            AuditTime::from_unix_ms(951_827_696_789).to_string(),
            "2000-02-29T12:34:56.789Z"
        );
        assert_eq!(AuditTime::from_unix_ms(-1).to_string(), "1969-12-31T23:59:59.999Z");
    }

    #[test]
    fn parse_inverts_display_across_years() {
        for ms in [0, 951_827_696_789, -86_400_001, 1_797_134_297_123, MIN_UNIX_MS, MAX_UNIX_MS] {
            let t = AuditTime::from_unix_ms(ms);
            assert_eq!(AuditTime::parse(&t.to_string()), Some(t), "{t}");
        }
    }

    #[test]
    fn compact_form_names_files() {
        assert_eq!(AuditTime::from_unix_ms(951_827_696_789).compact(), "20000229T123456Z");
        let sys = std::time::UNIX_EPOCH + std::time::Duration::from_millis(951_827_696_789);
        assert_eq!(AuditTime::from_system_time(sys).unix_ms(), 951_827_696_789);
    }

    #[test]
    fn parse_rejects_malformed_and_impossible_dates() {
        for bad in [
            "2026-02-29T00:00:00.000Z",
            "2026-13-01T00:00:00.000Z",
            "2026-01-01T24:00:00.000Z",
            "2026-01-01 00:00:00.000Z",
            "2026-01-01T00:00:00Z",
            "2026-01-0aT00:00:00.000Z",
        ] {
            assert_eq!(AuditTime::parse(bad), None, "{bad}");
        }
    }
}
