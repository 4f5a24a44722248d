//! The value rules that the scenario's own keys (`validate`) and its `[[fault]]` entries
//! (`faults`) are both checked by, and the number format their messages share. Kept apart so
//! that `validate` can use `faults` without `faults` reaching back into `validate`.

use std::fmt::Display;

use super::error::ScenarioError;
use super::source::{KeyPath, Source};

pub(crate) type R<T> = Result<T, ScenarioError>;

/// Longest run accepted, in ticks. Far beyond any real use; it keeps every tick index and every
/// `k·dt` exact in f64.
pub(crate) const MAX_TICKS: f64 = 1e10;

/// Numbers in messages: Rust's shortest form, exponent notation when plain would be unreadable.
pub(crate) fn num(v: f64) -> String {
    if v != 0.0 && !(1e-6..1e15).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Whether `x` is a positive whole multiple of `dt`, to a relative 1e-9 (so 0.1 over 0.01 counts
/// although neither is exact in binary).
pub(crate) fn is_multiple(x: f64, dt: f64) -> bool {
    let n = (x / dt).round();
    n >= 1.0 && (x - n * dt).abs() <= 1e-9 * x.abs().max(dt)
}

pub(super) fn positive(src: &Source, p: &KeyPath, v: f64) -> R<()> {
    if v > 0.0 {
        Ok(())
    } else {
        Err(src.bad(p, "must be > 0", num(v)))
    }
}

pub(super) fn non_negative(src: &Source, p: &KeyPath, v: f64) -> R<()> {
    if v >= 0.0 {
        Ok(())
    } else {
        Err(src.bad(p, "must be >= 0", num(v)))
    }
}

pub(super) fn unit_interval(src: &Source, p: &KeyPath, v: f64) -> R<()> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(src.bad(p, "must be in [0, 1]", num(v)))
    }
}

pub(super) fn multiple_of_dt(src: &Source, p: &KeyPath, v: f64, dt: f64) -> R<()> {
    positive(src, p, v)?;
    if is_multiple(v, dt) {
        Ok(())
    } else {
        Err(src.bad(
            p,
            format!("must be a multiple of dt_s = {}", num(dt)),
            num(v),
        ))
    }
}

pub(super) fn vector(values: &[f64]) -> String {
    let parts: Vec<String> = values.iter().map(|&v| num(v)).collect();
    format!("[{}]", parts.join(", "))
}

pub(super) fn entries(n: usize) -> String {
    if n == 1 {
        "1 entry".into()
    } else {
        format!("{n} entries")
    }
}

pub(super) fn exact_len(
    src: &Source,
    p: &KeyPath,
    v: &[f64],
    n: usize,
    layout: impl Display,
) -> R<()> {
    if v.len() == n {
        Ok(())
    } else {
        Err(src.bad(
            p,
            format!("must have {} {layout}", entries(n)),
            entries(v.len()),
        ))
    }
}
