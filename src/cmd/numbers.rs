//! Range-checked command-line numbers: each parser names the range and says what to give,
//! so a bad number is a usage error (exit 2), never a panic deep inside a run.

/// Largest seed: the largest integer a JSON reader that uses doubles keeps exactly (seeds
/// are recorded in audit trails and reports).
pub const MAX_SEED: u64 = (1 << 53) - 1;

pub fn seed(s: &str) -> Result<u64, String> {
    let seed: u64 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a whole number from 0 to {MAX_SEED}"))?;
    if seed > MAX_SEED {
        return Err(format!("{seed} is above {MAX_SEED}; pick a smaller seed"));
    }
    Ok(seed)
}

fn number(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !v.is_finite() {
        return Err(format!("{s} is not a finite number"));
    }
    Ok(v)
}

/// A pour's time budget, seconds: above 0 and at most the longest budget a recipe may give.
pub fn budget_s(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    let max = quama_engine::language::budget::MAX_TIME_LIMIT_S;
    if !(v > 0.0 && v <= max) {
        return Err(format!("a budget of {s} s is outside 0 to {max} s"));
    }
    Ok(v)
}

/// A mass, grams: 0 to 100 kg.
pub fn grams(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if !(0.0..=100_000.0).contains(&v) {
        return Err(format!("{s} g is outside 0 to 100000 g"));
    }
    Ok(v)
}

/// A controller gain or rate: finite and above 0, at most 10^6.
pub fn positive(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if !(v > 0.0 && v <= 1e6) {
        return Err(format!("{s} is outside 0 to 1000000 (it must be positive)"));
    }
    Ok(v)
}

/// A gain that may be zero (a derivative term switched off): finite, 0 to 10^6.
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if !(0.0..=1e6).contains(&v) {
        return Err(format!("{s} is outside 0 to 1000000"));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_out_of_range_are_refused_with_the_range() {
        assert_eq!(seed("7"), Ok(7));
        assert!(seed("18446744073709551615").unwrap_err().contains("pick a smaller seed"));
        assert!(seed("-1").is_err());
        assert_eq!(budget_s("15"), Ok(15.0));
        for bad in ["0", "-3", "1e300", "nan", "inf", "601"] {
            assert!(budget_s(bad).is_err(), "{bad}");
        }
        assert!(grams("-1").is_err() && grams("1e9").is_err() && grams("250").is_ok());
        assert!(positive("0").is_err() && positive("nan").is_err() && positive("2.5").is_ok());
    }
}
