//! A small JSON writer for the hot path (one pose or angle sample per report): keys are
//! written as literals (by the callers, with their punctuation), numbers with a fixed number
//! of decimals through integer formatting straight into the output, several times faster than
//! shortest-representation float formatting. Values too large for the fixed form go through
//! serde_json.

/// Two-digit pairs "00".."99" for writing two digits per division.
const PAIRS: &[u8; 200] = b"0001020304050607080910111213141516171819\
2021222324252627282930313233343536373839\
4041424344454647484950515253545556575859\
6061626364656667686970717273747576777879\
8081828384858687888990919293949596979899";

/// Writes the decimal digits of `v` ending at `buf[end]` (exclusive); returns the start.
#[inline]
fn digits(buf: &mut [u8], end: usize, mut v: u64) -> usize {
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

/// Number of decimal digits of `v`.
#[inline]
fn digit_count(v: u64) -> usize {
    v.checked_ilog10().map_or(1, |l| l as usize + 1)
}

/// Room for any number we write (sign, 20 digits, point, 12 decimals).
const ROOM: usize = 40;

/// Appends `ROOM` bytes to `out` (a fixed-size write, inlined) for digits written in place
/// (no intermediate buffer to copy: a variable-length copy is a `memmove` call, and reading
/// back just-written bytes stalls store forwarding); returns where they start. The caller
/// truncates to what it wrote.
#[inline]
fn room(out: &mut Vec<u8>) -> usize {
    let n = out.len();
    out.extend_from_slice(&[0u8; ROOM]);
    n
}

/// Appends a u64 in decimal.
#[inline]
pub(crate) fn uint(out: &mut Vec<u8>, v: u64) {
    let n = room(out);
    let len = digit_count(v);
    digits(&mut out[n..], len, v);
    out.truncate(n + len);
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
    // Layout in `buf` from 0: [sign][integer digits][.][fraction digits]; at most
    // 1 + 19 + 1 + 12 bytes (`int < 9e18`).
    let n = room(out);
    let buf = &mut out[n..];
    let mut point = 0;
    if v < 0.0 && scaled != 0 {
        buf[0] = b'-';
        point = 1;
    }
    point += digit_count(int);
    digits(buf, point, int);
    let mut end = point;
    if frac != 0 {
        buf[point] = b'.';
        let fraction = &mut buf[point + 1..point + 1 + decimals];
        // Fixed width, zero-padded; over six digits as two u32 halves (independent, short
        // dependency chains) instead of one u64 chain.
        if decimals > 6 {
            let (high, low) = fraction.split_at_mut(decimals - 6);
            padded(high, (frac / 1_000_000) as u32);
            padded(low, (frac % 1_000_000) as u32);
        } else {
            padded(fraction, frac as u32);
        }
        // Trailing zeros dropped (frac != 0: a non-zero digit stops the scan).
        end = point + 1 + decimals;
        while buf[end - 1] == b'0' {
            end -= 1;
        }
    }
    out.truncate(n + end);
}

/// Writes `v` as exactly `dst.len()` decimal digits, zero-padded (`v < 10^len`).
#[inline]
fn padded(dst: &mut [u8], mut v: u32) {
    let mut i = dst.len();
    while i >= 2 {
        let pair = (v % 100) as usize * 2;
        v /= 100;
        dst[i - 2..i].copy_from_slice(&PAIRS[pair..pair + 2]);
        i -= 2;
    }
    if i == 1 {
        dst[0] = b'0' + (v % 10) as u8;
    }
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

    /// The previous (single u64 chain) formatter, as the reference for [`fixed`].
    fn reference(v: f64, decimals: usize) -> String {
        if !v.is_finite() {
            return "null".into();
        }
        let scale = POW10[decimals];
        let a = v.abs();
        let mut int = a as u64;
        let mut frac = ((a - int as f64) * POW10_F[decimals] + 0.5) as u64;
        if frac >= scale {
            frac -= scale;
            int += 1;
        }
        let sign = if v < 0.0 && (int | frac) != 0 {
            "-"
        } else {
            ""
        };
        if frac == 0 {
            return format!("{sign}{int}");
        }
        let digits = format!("{frac:0decimals$}");
        format!("{sign}{int}.{}", digits.trim_end_matches('0'))
    }

    #[test]
    fn fixed_matches_the_reference_on_many_values() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for i in 0..20_000u32 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let mantissa = (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            let v = mantissa * 10f64.powi((i % 17) as i32 - 10);
            for d in [0, 3, 6, 9, 12] {
                assert_eq!(f(v, d), reference(v, d), "{v} to {d} decimals");
            }
        }
    }
}
