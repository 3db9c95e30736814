//! Small statistics helpers (numpy conventions) and interval arithmetic on time windows.

/// Mean of `v`, `None` when empty.
pub fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Root mean square of `v`, `None` when empty.
pub fn rms(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt())
}

/// The `p`-th percentile (0..=100) of `v` with linear interpolation between order statistics
/// (numpy's default `method="linear"`), `None` when empty. NaNs sort last.
pub fn percentile(v: &[f64], p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let pos = (p.clamp(0.0, 100.0) / 100.0) * (s.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let w = pos - lo as f64;
    Some(s[lo] + (s[hi] - s[lo]) * w)
}

/// Median (50th percentile).
pub fn median(v: &[f64]) -> Option<f64> {
    percentile(v, 50.0)
}

/// `[t0, t1]` minus the union of `holes`, as sorted disjoint intervals (empty ones dropped).
pub fn subtract_intervals(window: (f64, f64), holes: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut holes: Vec<(f64, f64)> = holes.iter().map(|&(a, b)| (a.min(b), a.max(b))).collect();
    holes.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = Vec::new();
    let mut start = window.0;
    for (a, b) in holes {
        if b <= start {
            continue;
        }
        if a >= window.1 {
            break;
        }
        if a > start {
            out.push((start, a));
        }
        start = start.max(b);
    }
    if start < window.1 {
        out.push((start, window.1));
    }
    out
}

/// Total length of the intersection of two sets of sorted disjoint intervals.
pub fn overlap_length(a: &[(f64, f64)], b: &[(f64, f64)]) -> f64 {
    let (mut i, mut j, mut total) = (0, 0, 0.0);
    while i < a.len() && j < b.len() {
        let lo = a[i].0.max(b[j].0);
        let hi = a[i].1.min(b[j].1);
        if hi > lo {
            total += hi - lo;
        }
        if a[i].1 < b[j].1 {
            i += 1;
        } else {
            j += 1;
        }
    }
    total
}

/// Merges intervals given in ascending order of start into sorted disjoint ones.
pub fn merge_sorted(intervals: impl IntoIterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (a, b) in intervals {
        match out.last_mut() {
            Some(last) if a <= last.1 => last.1 = last.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_match_numpy_linear() {
        let v = [4.0, 1.0, 3.0, 2.0];
        // numpy.percentile([1, 2, 3, 4], [0, 50, 90, 99, 100]) = 1, 2.5, 3.7, 3.97, 4
        assert_eq!(percentile(&v, 0.0), Some(1.0));
        assert_eq!(percentile(&v, 50.0), Some(2.5));
        assert!((percentile(&v, 90.0).unwrap() - 3.7).abs() < 1e-12);
        assert!((percentile(&v, 99.0).unwrap() - 3.97).abs() < 1e-12);
        assert_eq!(percentile(&v, 100.0), Some(4.0));
        assert_eq!(percentile(&[], 50.0), None);
        assert_eq!(mean(&v), Some(2.5));
        assert!((rms(&[3.0, 4.0]).unwrap() - 12.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn interval_arithmetic() {
        let w = subtract_intervals(
            (0.0, 10.0),
            &[(2.0, 3.0), (8.0, 12.0), (2.5, 4.0), (-5.0, -1.0)],
        );
        assert_eq!(w, vec![(0.0, 2.0), (4.0, 8.0)]);
        assert_eq!(subtract_intervals((0.0, 1.0), &[(-1.0, 2.0)]), vec![]);
        let m = merge_sorted([(0.0, 1.0), (0.5, 1.5), (3.0, 4.0)]);
        assert_eq!(m, vec![(0.0, 1.5), (3.0, 4.0)]);
        assert_eq!(overlap_length(&w, &m), 1.5);
    }
}
