//! A small JSON writer for the hot path (one pose or angle sample per report): keys are
//! written as literals and numbers with a fixed number of decimals through integer
//! formatting, several times faster than shortest-representation float formatting. Values too
//! large for the fixed form, and covariances, go through serde_json.

/// Appends `"key":` (the key must need no escaping: our keys are literals).
#[inline]
pub(crate) fn key(out: &mut Vec<u8>, key: &str) {
    out.push(b'"');
    out.extend_from_slice(key.as_bytes());
    out.extend_from_slice(b"\":");
}

/// Two-digit pairs "00".."99" for writing two digits per division.
const PAIRS: &[u8; 200] = b"0001020304050607080910111213141516171819\
2021222324252627282930313233343536373839\
4041424344454647484950515253545556575859\
6061626364656667686970717273747576777879\
8081828384858687888990919293949596979899";

/// Writes the decimal digits of `v` ending at `buf[end]` (exclusive); returns the start.
#[inline]
fn digits(buf: &mut [u8; 40], end: usize, mut v: u64) -> usize {
    let mut i = end;
    while v >= 100 {
        let pair = (v % 100) as usize * 2;
        v /= 100;
        i -= 2;
        buf[i..i + 2].copy_from_slice(&PAIRS[pair..pair + 2]);
    }
    if v >= 10 {
        let pair = v as usize * 2;
        i -= 2;
        buf[i..i + 2].copy_from_slice(&PAIRS[pair..pair + 2]);
    } else {
        i -= 1;
        buf[i] = b'0' + v as u8;
    }
    i
}

/// Appends a u64 in decimal.
#[inline]
pub(crate) fn uint(out: &mut Vec<u8>, v: u64) {
    let mut buf = [0u8; 40];
    let start = digits(&mut buf, 40, v);
    out.extend_from_slice(&buf[start..]);
}

const POW10_F: [f64; 13] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12,
];

const POW10: [u64; 13] = [
    1,
    10,
    100,
    1_000,
    10_000,
    100_000,
    1_000_000,
    10_000_000,
    100_000_000,
    1_000_000_000,
    10_000_000_000,
    100_000_000_000,
    1_000_000_000_000,
];

/// Appends `v` rounded to `decimals` (at most 12) decimals, trailing zeros dropped; `null` if
/// not finite; serde_json's shortest form when `v` is too large for the fixed form.
#[inline]
pub(crate) fn fixed(out: &mut Vec<u8>, v: f64, decimals: usize) {
    if !v.is_finite() {
        out.extend_from_slice(b"null");
        return;
    }
    let decimals = decimals.min(12);
    let scale = POW10[decimals];
    let scale_f = POW10_F[decimals];
    let a = v.abs();
    if a * scale_f >= 9.0e18 {
        let _ = serde_json::to_writer(&mut *out, &v);
        return;
    }
    // Integer and fraction apart: no 64-bit division by a variable, no libm call.
    let mut int = a as u64;
    let mut frac = ((a - int as f64) * scale_f + 0.5) as u64;
    if frac >= scale {
        frac -= scale;
        int += 1;
    }
    let scaled = int | frac;
    // Layout in `buf`: [sign][integer digits][.][fraction digits], built from the end.
    let mut buf = [0u8; 40];
    let mut end = 40;
    if frac != 0 {
        let mut n = decimals;
        while frac.is_multiple_of(10) {
            frac /= 10;
            n -= 1;
        }
        let start = digits(&mut buf, end, frac);
        // Leading zeros of the fraction.
        let first = end - n;
        buf[first..start].fill(b'0');
        end = first - 1;
        buf[end] = b'.';
    }
    let mut start = digits(&mut buf, end, int);
    if v < 0.0 && scaled != 0 {
        start -= 1;
        buf[start] = b'-';
    }
    out.extend_from_slice(&buf[start..]);
}

/// Appends `v` as [`fixed`], or `null` for `None`.
#[inline]
pub(crate) fn opt_fixed(out: &mut Vec<u8>, v: Option<f64>, decimals: usize) {
    match v {
        Some(v) => fixed(out, v, decimals),
        None => out.extend_from_slice(b"null"),
    }
}

/// Appends `[a, b, c]` with [`fixed`] numbers.
#[inline]
pub(crate) fn fixed3(out: &mut Vec<u8>, v: [f64; 3], decimals: usize) {
    out.push(b'[');
    fixed(out, v[0], decimals);
    out.push(b',');
    fixed(out, v[1], decimals);
    out.push(b',');
    fixed(out, v[2], decimals);
    out.push(b']');
}

/// A string as a JSON literal (with quotes, escaped), computed once for reuse.
pub(crate) fn string_literal(s: &str) -> Box<[u8]> {
    serde_json::to_vec(s)
        .unwrap_or_else(|_| b"\"\"".to_vec())
        .into_boxed_slice()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(v: f64, d: usize) -> String {
        let mut out = Vec::new();
        fixed(&mut out, v, d);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn fixed_numbers_are_valid_json_and_round_right() {
        assert_eq!(f(0.0, 6), "0");
        assert_eq!(f(-0.0, 6), "0");
        assert_eq!(f(1.5, 6), "1.5");
        assert_eq!(f(-0.25, 6), "-0.25");
        assert_eq!(f(0.123456789, 6), "0.123457");
        assert_eq!(f(0.9999999, 6), "1");
        assert_eq!(f(-0.0000001, 6), "0");
        assert_eq!(f(0.000001, 6), "0.000001");
        assert_eq!(f(12345.000000001, 9), "12345.000000001");
        assert_eq!(f(f64::NAN, 6), "null");
        assert_eq!(f(1.5e-9, 12), "0.0000000015");
        assert_eq!(f(-2.000000000001, 12), "-2.000000000001");
        assert_eq!(f(123.456, 0), "123");
        assert_eq!(f(f64::INFINITY, 6), "null");
        assert_eq!(serde_json::from_str::<f64>(&f(1e300, 6)).unwrap(), 1e300);
        for v in [3.25e-3, -7.5, 1234.5678, 0.1, 9.87654321e5] {
            let back: f64 = serde_json::from_str(&f(v, 9)).unwrap();
            assert!(
                (back - v).abs() <= 0.5e-9 * v.abs().max(1.0),
                "{v} -> {back}"
            );
        }
        let mut out = Vec::new();
        uint(&mut out, 0);
        out.push(b' ');
        uint(&mut out, u64::MAX);
        assert_eq!(out, b"0 18446744073709551615");
    }
}
