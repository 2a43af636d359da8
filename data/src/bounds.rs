//! Bounds of count-like values read from configs and files (iterations, epochs, repeats): one
//! check, one message naming the key, the value and the bound, so that a typo of `1e30` is
//! refused before it turns into 18,446,744,073,709,551,615 iterations. The command line's
//! counts are bounded the same way by clap's ranged parsers (`src/cli/arg_checks.rs`).

use std::ops::RangeInclusive;

use crate::error::{DataError, Result};

/// Checks that `value` of `key` lies in `range`; returns it.
pub fn count(key: &str, value: u64, range: RangeInclusive<u64>) -> Result<u64> {
    if range.contains(&value) {
        Ok(value)
    } else {
        Err(DataError::invalid(format!(
            "{key} = {value}: expected {}..={}",
            range.start(),
            range.end()
        )))
    }
}

/// Checks that a real-valued amount of `key` (epochs, say) is finite and in `lo..=hi`.
pub fn amount(key: &str, value: f64, lo: f64, hi: f64) -> Result<f64> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(value)
    } else {
        Err(DataError::invalid(format!(
            "{key} = {value}: expected a finite number in {lo}..={hi}"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_amounts_outside_their_bounds_are_named() {
        assert_eq!(count("[train] iterations", 5, 1..=10).unwrap(), 5);
        let e = count("[train] iterations", 11, 1..=10)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "[train] iterations = 11: expected 1..=10");
        assert_eq!(amount("[train] epochs", 30.0, 0.0, 1e4).unwrap(), 30.0);
        for bad in [1e30, f64::NAN, f64::INFINITY, -1.0] {
            let e = amount("[train] epochs", bad, 0.0, 1e4)
                .unwrap_err()
                .to_string();
            assert!(
                e.starts_with("[train] epochs = ") && e.contains("0..=10000"),
                "{e}"
            );
        }
    }
}
