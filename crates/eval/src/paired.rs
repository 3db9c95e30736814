//! Two trackers scored on the same measurements (`lighthouse eval --paired-with`): the figures
//! of each over the fixes both gave, and how many fixes each gave that the other did not.
//!
//! Trackers that publish for different shares of the measurements cannot be ranked by their
//! all-fix figures alone: the one that also fixes the hard measurements (one lighthouse in
//! view, a stream missing) scores those too. Over the measurements both fixed, the comparison
//! is like for like; with the all-fix figures and the coverage it gives the whole picture.

use crate::engine::{Evaluation, FixRecord};
use crate::stats::{mean, nees, percentile};
use serde::Serialize;
use std::collections::BTreeMap;

/// One tracker's figures over the common fixes ([`PairedReport`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedSide {
    /// The tracker's name.
    pub tracker: String,
    /// All its scored fixes (common or not).
    pub fixes: usize,
    /// Mean absolute error per axis over the common fixes, metres.
    pub mae_m: [f64; 3],
    /// Median 3D error over the common fixes, metres.
    pub p50_3d_m: Option<f64>,
    /// 99th percentile of the 3D error over the common fixes, metres.
    pub p99_3d_m: Option<f64>,
    /// Mean NEES over the common fixes that carry a covariance (`None`: none does).
    pub nees_mean: Option<f64>,
}

/// [`paired`]'s result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedReport {
    /// Measurements both trackers gave a scored fix for.
    pub common: usize,
    /// The first tracker (the one `--tracker` names).
    pub this: PairedSide,
    /// The other (`--paired-with`).
    pub other: PairedSide,
    /// Scored fixes of the first tracker at measurements the other gave none for.
    pub this_only: usize,
    /// Scored fixes of the other at measurements the first gave none for.
    pub other_only: usize,
}

/// Pairs the scored fixes of two evaluations of the same measurements by the fix's time (a
/// fix carries the time of the measurement that made it) and scores each over the pairs.
pub fn paired(this: &Evaluation, other: &Evaluation) -> PairedReport {
    paired_fixes(
        (&this.report.tracker, &this.fixes),
        (&other.report.tracker, &other.fixes),
    )
}

/// [`paired`] on `(tracker name, scored fixes)`.
pub fn paired_fixes(this: (&str, &[FixRecord]), other: (&str, &[FixRecord])) -> PairedReport {
    let mut by_time: BTreeMap<u64, &FixRecord> = BTreeMap::new();
    for f in other.1 {
        by_time.entry(f.fix.time_s.to_bits()).or_insert(f);
    }
    let mut pairs: Vec<(&FixRecord, &FixRecord)> = Vec::new();
    for f in this.1 {
        if let Some(g) = by_time.remove(&f.fix.time_s.to_bits()) {
            pairs.push((f, g));
        }
    }
    let side = |(name, fixes): (&str, &[FixRecord]),
                pick: &dyn Fn(&(&FixRecord, &FixRecord)) -> FixRecord| {
        let records: Vec<FixRecord> = pairs.iter().map(pick).collect();
        let axis = |k: usize| -> f64 {
            mean(
                &records
                    .iter()
                    .map(|r| r.error_m[k].abs())
                    .collect::<Vec<_>>(),
            )
            .unwrap_or(f64::NAN)
        };
        let e3: Vec<f64> = records.iter().map(|r| r.error_3d_m).collect();
        let nees_values: Vec<f64> = records
            .iter()
            .filter_map(|r| nees(&r.error_m, r.fix.covariance_m2.as_ref()?))
            .collect();
        PairedSide {
            tracker: name.to_string(),
            fixes: fixes.len(),
            mae_m: [axis(0), axis(1), axis(2)],
            p50_3d_m: percentile(&e3, 50.0),
            p99_3d_m: percentile(&e3, 99.0),
            nees_mean: mean(&nees_values),
        }
    };
    PairedReport {
        common: pairs.len(),
        this: side(this, &|p| *p.0),
        other: side(other, &|p| *p.1),
        this_only: this.1.len() - pairs.len(),
        other_only: other.1.len() - pairs.len(),
    }
}

impl PairedReport {
    /// The comparison as table lines (appended to `lighthouse eval`'s table).
    pub fn to_table(&self) -> String {
        let cm = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.2}", v * 100.0));
        let line = |s: &PairedSide| {
            format!(
                "  {:<12} MAE {:.2} / {:.2} / {:.2} cm  p50 {}  p99 {} cm  NEES {}  ({} fixes in all)\n",
                s.tracker,
                s.mae_m[0] * 100.0,
                s.mae_m[1] * 100.0,
                s.mae_m[2] * 100.0,
                cm(s.p50_3d_m),
                cm(s.p99_3d_m),
                s.nees_mean.map_or("-".to_string(), |n| format!("{n:.2}")),
                s.fixes
            )
        };
        format!(
            "paired with {} over the {} measurements both fixed ({} only by {}, {} only by {}):\n{}{}",
            self.other.tracker,
            self.common,
            self.this_only,
            self.this.tracker,
            self.other_only,
            self.other.tracker,
            line(&self.this),
            line(&self.other)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lighthouse_track::{Fix, LighthouseSet, Method, Quality};

    fn record(time_s: f64, error: f64) -> FixRecord {
        FixRecord {
            truth_time_s: time_s,
            fix: Fix {
                time_s,
                position_m: [error, 0.0, 0.0],
                covariance_m2: Some([[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]]),
                method: Method::Ekf,
                reprojection_rms_deg: None,
                ray_distance_m: None,
                max_age_s: 0.0,
                lighthouses: LighthouseSet::default(),
                quality: Quality::Good,
            },
            truth_m: [0.0; 3],
            error_m: [error, 0.0, 0.0],
            error_3d_m: error.abs(),
        }
    }

    #[test]
    fn only_the_measurements_both_fixed_are_compared() {
        // `a` fixes t = 0..10 with 1 cm errors; `b` only t = 5..15 with 2 cm, plus a 1 m
        // error at t = 12 that `a` never fixed: it must not enter the comparison.
        let a: Vec<FixRecord> = (0..10).map(|t| record(f64::from(t), 0.01)).collect();
        let mut b: Vec<FixRecord> = (5..15).map(|t| record(f64::from(t), 0.02)).collect();
        b[7] = record(12.0, 1.0);
        let p = paired_fixes(("a", &a), ("b", &b));
        assert_eq!(p.common, 5);
        assert_eq!((p.this_only, p.other_only), (5, 5));
        assert_eq!((p.this.fixes, p.other.fixes), (10, 10));
        assert!((p.this.mae_m[0] - 0.01).abs() < 1e-12, "{p:?}");
        assert!((p.other.mae_m[0] - 0.02).abs() < 1e-12, "{p:?}");
        assert!((p.other.p99_3d_m.unwrap() - 0.02).abs() < 1e-12, "{p:?}");
        // NEES of a 2 cm error under a 1 cm sigma: 4.
        assert!((p.other.nees_mean.unwrap() - 4.0).abs() < 1e-9, "{p:?}");
        let table = p.to_table();
        assert!(
            table.contains("over the 5 measurements both fixed"),
            "{table}"
        );
    }

    #[test]
    fn a_tracker_paired_with_itself_matches_everywhere() {
        let a: Vec<FixRecord> = (0..20).map(|t| record(f64::from(t) * 0.1, 0.003)).collect();
        let p = paired_fixes(("a", &a), ("a", &a));
        assert_eq!((p.common, p.this_only, p.other_only), (20, 0, 0));
        assert_eq!(p.this.mae_m, p.other.mae_m);
    }
}
