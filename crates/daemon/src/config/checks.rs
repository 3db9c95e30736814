//! The range checks every number of the configuration goes through, and the key-chunk rule of
//! names.

/// A number out of its range: the key it is at, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct OutOfRange {
    pub key: &'static str,
    pub message: String,
}

/// `Ok` when `v` is finite and in `[lo, hi]`; else an error naming `key`.
// `!(..)` on purpose: NaN must fail the range check.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
pub(super) fn range_f(key: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), OutOfRange> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(OutOfRange {
            key,
            message: format!("{v} is not a finite number in [{lo}, {hi}]"),
        })
    }
}

/// `Ok` when `v` is in `[lo, hi]`; else an error naming `key`.
pub(super) fn range_u(key: &'static str, v: u64, lo: u64, hi: u64) -> Result<(), OutOfRange> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(OutOfRange {
            key,
            message: format!("{v} is not in [{lo}, {hi}]"),
        })
    }
}

/// Whether `s` can be one chunk of a Zenoh key (non-empty, no separators or wildcards).
pub(super) fn is_key_chunk(s: &str) -> bool {
    !s.is_empty() && !s.contains(['/', '*', '$', '?', '#', ' '])
}
