//! Command-line numbers that must be finite and in range, as clap value
//! parsers (`#[arg(value_parser = dpx_host::numbers::positive)]`): a bad one
//! is refused with its reason before the command starts, never turned into
//! a panic deep inside it.

/// A finite number above 0 (a rate, a duration in seconds).
pub fn positive(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("must be above 0, got {v}"))
    }
}

/// A finite number of at least 0.
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("must be at least 0, got {v}"))
    }
}

/// A share in [0, 1].
pub fn share(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must be in [0, 1], got {v}"))
    }
}

/// A finite number.
pub fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("must be a finite number, got {s}"))
    }
}

/// A whole number of at least 1 (a count of steps, episodes, rows).
pub fn count(s: &str) -> Result<usize, String> {
    let v: usize = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a whole number of at least 1"))?;
    if v >= 1 {
        Ok(v)
    } else {
        Err("must be at least 1, got 0".into())
    }
}

/// A whole number of at least 1, as `u64`.
pub fn count_u64(s: &str) -> Result<u64, String> {
    count(s).map(|v| v as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_numbers_are_refused_with_their_reason() {
        assert_eq!(positive("1000"), Ok(1000.0));
        assert!(positive("0").unwrap_err().contains("above 0"));
        assert!(positive("-5").unwrap_err().contains("above 0"));
        assert!(positive("NaN").unwrap_err().contains("finite"));
        assert!(positive("inf").unwrap_err().contains("finite"));
        assert!(positive("fast").unwrap_err().contains("not a number"));
        assert_eq!(non_negative("0"), Ok(0.0));
        assert!(non_negative("-0.1").is_err());
        assert_eq!(share("0.25"), Ok(0.25));
        assert!(share("1.5").is_err());
        assert_eq!(count("3"), Ok(3));
        assert!(count("0").unwrap_err().contains("at least 1"));
        assert!(count("-1").is_err());
        assert!(count("99999999999999999999999").is_err());
    }
}
