//! The bounds and checks every scenario config is validated with: counts, coordinates and
//! numbers, each failure naming its field.

use crate::sim::SimError;

/// Upper bound on agents and on obstacles per world (a guard against typos such as an extra
/// zero allocating gigabytes).
pub const MAX_BODIES: usize = 100_000;
/// Upper bound on |coordinate| in configs (m).
pub const MAX_COORDINATE: f64 = 1e6;
/// Upper bound on planner threads.
pub const MAX_THREADS: usize = 256;

/// Fails unless `value` lies in `1..=max` (or `0..=max` when `zero_ok`).
pub(crate) fn count_in_range(field: &str, value: usize, zero_ok: bool, max: usize) -> Result<(), SimError> {
    let min = if zero_ok { 0 } else { 1 };
    if value < min || value > max {
        return Err(SimError::config(field, format!("must lie in {min}..={max}, got {value}")));
    }
    Ok(())
}

/// Fails unless `v` is a positive finite number.
pub(crate) fn positive(field: &str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SimError::config(field, format!("must be a positive finite number, got {v}")))
    }
}

/// Fails unless `v` is a finite number >= 0.
pub(crate) fn non_negative(field: &str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SimError::config(field, format!("must be a finite number >= 0, got {v}")))
    }
}
