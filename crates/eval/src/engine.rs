//! The evaluation engine: feeds measurements to a tracker in time order, pairs every fix with
//! the truth at the fix's time, and computes the paper's table.
use lighthouse_data::AngleStream;
use lighthouse_geometry::{LighthousePose, project};
use lighthouse_track::{Fix, Quality, Tracker};
use serde::Serialize;
use std::collections::BTreeMap;

use crate::error::{EvalError, Result};
use crate::input::EvalMeasurement;
use crate::stats::{
    NeesStats, mean, median, merge_sorted, overlap_length, percentile, rms, subtract_intervals,
};
use crate::truth::TruthSource;

/// How to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// `truth_time_s = measurement time_s * truth_time_scale - truth_offset_s` (take 5's truth
    /// angles: 32.0492; take 3's OptiTrack: 52.409).
    pub truth_offset_s: f64,
    /// Seconds of truth time per second of mote time: 1 for the recordings' own convention
    /// (`mote_ticks / 10.82e6`); `10.82e6 / f` re-times the truth to a mote clock of `f` Hz
    /// (see [`crate::timing`]).
    pub truth_time_scale: f64,
    /// Only fixes and measurements with truth time in this interval are scored (it is further
    /// narrowed to the truth source's [`TruthSource::valid_window`]). `None`: all of them.
    pub window_s: Option<(f64, f64)>,
    /// Intervals of truth time left out of the scores (`--exclude T0 T1`).
    pub exclude_s: Vec<(f64, f64)>,
    /// Angle errors above this many degrees count as outliers (the paper: 10).
    pub outlier_deg: f64,
    /// A fix covers the time from it up to this many seconds after it, for the fraction of
    /// time with a fix.
    pub fix_hold_s: f64,
}

impl EvalConfig {
    /// The truth time of mote time `time_s`.
    pub fn to_truth_time(&self, time_s: f64) -> f64 {
        time_s * self.truth_time_scale - self.truth_offset_s
    }
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            truth_offset_s: 0.0,
            truth_time_scale: 1.0,
            window_s: None,
            exclude_s: Vec::new(),
            outlier_deg: 10.0,
            fix_hold_s: 0.1,
        }
    }
}

/// One scored fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixRecord {
    /// Truth time of the fix, seconds.
    pub truth_time_s: f64,
    /// The tracker's fix.
    pub fix: Fix,
    /// The true position at that time, metres.
    pub truth_m: [f64; 3],
    /// `fix - truth` per axis, metres.
    pub error_m: [f64; 3],
    /// Length of the error vector, metres.
    pub error_3d_m: f64,
}

/// One scored measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleRecord {
    /// Truth time of the measurement, seconds.
    pub truth_time_s: f64,
    /// The measurement and its row.
    pub measurement: EvalMeasurement,
    /// The true angle, radians, when known.
    pub truth_rad: Option<f64>,
    /// The quality class of the fix the tracker returned for this measurement (`None`: no
    /// fix).
    pub fix_quality: Option<Quality>,
}

/// The figures of the fixes of one quality class ([`EvalReport::classes`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassStats {
    /// Scored fixes of the class.
    pub fixes: usize,
    /// Mean absolute error per axis, metres.
    pub mae_m: [f64; 3],
    /// Median of the 3D error, metres.
    pub p50_3d_m: Option<f64>,
    /// 99th percentile of the 3D error, metres.
    pub p99_3d_m: Option<f64>,
    /// Valid measurements in the scored time whose fix is of this class, over all of them.
    pub fraction_measurements: Option<f64>,
    /// NEES figures of the class's fixes.
    pub nees: Option<NeesStats>,
    /// [`NeesStats::mean`].
    pub nees_mean: Option<f64>,
    /// [`NeesStats::in_95`].
    pub nees_in_95: Option<f64>,
    /// [`NeesStats::in_68`].
    pub nees_in_68: Option<f64>,
}

/// Angle-error statistics of one stream (measured minus true angle).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StreamStats {
    /// Stream name (`azA`, `elA`, ...).
    pub stream: String,
    /// Scored measurements with a known truth angle.
    pub measurements: usize,
    /// RMS error over all of them, degrees.
    pub rms_deg: Option<f64>,
    /// How many are outliers (|error| > [`EvalConfig::outlier_deg`]).
    pub outliers: usize,
    /// RMS error without the outliers, degrees.
    pub rms_without_outliers_deg: Option<f64>,
    /// Median absolute error, degrees.
    pub median_abs_deg: Option<f64>,
}

/// The paper's table (and a few more figures) of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// The tracker's name.
    pub tracker: String,
    /// The truth source's name.
    pub truth: String,
    /// The scored interval of truth time (after narrowing to the truth and the data).
    pub window_s: Option<[f64; 2]>,
    /// The excluded intervals of truth time.
    pub exclude_s: Vec<[f64; 2]>,
    /// Scored fixes (in the window, not excluded, truth known).
    pub fixes: usize,
    /// All fixes the tracker produced over the whole log.
    pub fixes_produced: usize,
    /// Fixes in the window for which the truth was unknown (not scored).
    pub fixes_without_truth: usize,
    /// Mean absolute error per axis, metres.
    pub mae_m: [f64; 3],
    /// Median absolute error per axis, metres.
    pub median_abs_m: [f64; 3],
    /// Root mean square error per axis, metres.
    pub rmse_m: [f64; 3],
    /// Mean 3D error, metres.
    pub mean_3d_m: Option<f64>,
    /// 50th percentile (median) of the 3D error, metres.
    pub p50_3d_m: Option<f64>,
    /// 90th percentile of the 3D error, metres.
    pub p90_3d_m: Option<f64>,
    /// 99th percentile of the 3D error, metres.
    pub p99_3d_m: Option<f64>,
    /// Largest 3D error, metres.
    pub max_3d_m: Option<f64>,
    /// Consistency of the claimed covariance (fixes that carry one): NEES `e^T C^-1 e` per
    /// fix; null for trackers without a covariance.
    pub nees: Option<NeesStats>,
    /// [`NeesStats::mean`] (3 for an honest covariance).
    pub nees_mean: Option<f64>,
    /// [`NeesStats::in_95`]: fraction of fixes whose truth lies inside the 95% ellipsoid.
    pub nees_in_95: Option<f64>,
    /// [`NeesStats::in_68`]: fraction inside the 68% ellipsoid.
    pub nees_in_68: Option<f64>,
    /// The same figures per quality class of the fixes (`good`, `coarse`,
    /// `unobservable-range`; classes without a fix are left out).
    pub classes: BTreeMap<String, ClassStats>,
    /// Angle errors per stream.
    pub angle_streams: Vec<StreamStats>,
    /// Valid measurements in the scored time.
    pub measurements: usize,
    /// Of those, how many got a fix from the tracker.
    pub measurements_with_fix: usize,
    /// `measurements_with_fix / measurements`.
    pub fraction_measurements_with_fix: Option<f64>,
    /// Share of the scored measurements at which at least two lighthouses had an angle at
    /// most [`lighthouse_track::DEFAULT_MAX_AGE_S`] old (the measurement itself counts): the
    /// most a tracker's `good` class can cover with the default `max_age_s`, whatever it does.
    pub fraction_two_lighthouses_fresh: Option<f64>,
    /// Length of the scored time, seconds.
    pub scored_time_s: f64,
    /// Fraction of the scored time within [`EvalConfig::fix_hold_s`] after a fix.
    pub fraction_time_with_fix: Option<f64>,
    /// The [`EvalConfig::fix_hold_s`] used, seconds.
    pub fix_hold_s: f64,
    /// The [`EvalConfig::outlier_deg`] used, degrees.
    pub outlier_deg: f64,
    /// The [`EvalConfig::truth_offset_s`] used, seconds.
    pub truth_offset_s: f64,
    /// The [`EvalConfig::truth_time_scale`] used.
    pub truth_time_scale: f64,
    /// What an adaptive tracker had learned by the end of the run ([`Tracker::adaptation`]):
    /// the angle noise it settled on per lighthouse and axis, its motion-model probabilities.
    pub adaptation: Option<AdaptationReport>,
}

/// [`EvalReport::adaptation`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AdaptationReport {
    /// Angle noise (1 sigma) in use per lighthouse `[az, el]`, degrees, at the end of the run.
    pub angle_std_deg: Vec<[f64; 2]>,
    /// Probabilities of the motion models `[steady, agile]` at the end; `None` with one model.
    pub motion_models: Option<[f64; 2]>,
    /// The steady model's learned process-noise scale; `None` where it does not adapt.
    pub steady_process_scale: Option<f64>,
}

/// A whole evaluation: the table and the per-fix and per-measurement records (for plots).
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// The table.
    pub report: EvalReport,
    /// Every scored fix, in time order.
    pub fixes: Vec<FixRecord>,
    /// Every scored measurement, in time order.
    pub angles: Vec<AngleRecord>,
}

/// Whether truth time `t` is scored: inside the closed `window`, outside every closed exclusion.
fn is_scored(t: f64, window: (f64, f64), exclude: &[(f64, f64)]) -> bool {
    t >= window.0 && t <= window.1 && !exclude.iter().any(|&(a, b)| t >= a.min(b) && t <= a.max(b))
}

/// Runs `tracker` over `measurements` (sorted by time here, stably) and scores it against
/// `truth`. `poses` serve to project the truth position to angles when the source has no truth
/// angle of its own.
pub fn evaluate(
    tracker: &mut dyn Tracker,
    measurements: &[EvalMeasurement],
    truth: &dyn TruthSource,
    poses: &[LighthousePose],
    config: &EvalConfig,
) -> Result<Evaluation> {
    let valid = config.truth_offset_s.is_finite()
        && config.truth_time_scale.is_finite()
        && config.truth_time_scale > 0.0
        && config.outlier_deg.is_finite()
        && config.outlier_deg > 0.0
        && config.fix_hold_s.is_finite()
        && config.fix_hold_s >= 0.0;
    if !valid {
        return Err(EvalError::Config(format!(
            "truth_offset_s {} must be finite, truth_time_scale {}, outlier_deg {} and fix_hold_s {} \
             positive",
            config.truth_offset_s, config.truth_time_scale, config.outlier_deg, config.fix_hold_s
        )));
    }
    let mut ordered = measurements.to_vec();
    ordered.sort_by(|a, b| a.measurement.time_s.total_cmp(&b.measurement.time_s));
    let to_truth = |t: f64| config.to_truth_time(t);

    // The scored window: config ∩ truth validity ∩ the data's time span.
    let mut window = config
        .window_s
        .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    if let Some((a, b)) = truth.valid_window() {
        window = (window.0.max(a), window.1.min(b));
    }
    if let (Some(first), Some(last)) = (ordered.first(), ordered.last()) {
        window = (
            window.0.max(to_truth(first.measurement.time_s)),
            window.1.min(to_truth(last.measurement.time_s)),
        );
    }
    let scored = if window.0 <= window.1 {
        subtract_intervals(window, &config.exclude_s)
    } else {
        Vec::new()
    };

    let mut fixes = Vec::new();
    let mut angles = Vec::new();
    let mut fixes_produced = 0;
    let mut fixes_without_truth = 0;
    let mut hold = Vec::new();
    let mut last_seen_s: Vec<f64> = Vec::new();
    let mut two_fresh = 0usize;
    for m in &ordered {
        let fix = tracker.update(&m.measurement);
        let t = to_truth(m.measurement.time_s);
        let lighthouse = m.measurement.lighthouse;
        if last_seen_s.len() <= lighthouse {
            last_seen_s.resize(lighthouse + 1, f64::NEG_INFINITY);
        }
        last_seen_s[lighthouse] = m.measurement.time_s;
        if is_scored(t, window, &config.exclude_s) {
            let fresh = last_seen_s
                .iter()
                .filter(|&&seen| m.measurement.time_s - seen <= lighthouse_track::DEFAULT_MAX_AGE_S)
                .count();
            two_fresh += usize::from(fresh >= 2);
            let truth_rad = truth.angle_of(m, t).or_else(|| {
                let pose = poses.get(m.measurement.lighthouse)?;
                let (az, el) = project(pose, &truth.position_at(t)?)?;
                Some(if m.measurement.axis.index() == 0 {
                    az
                } else {
                    el
                })
            });
            angles.push(AngleRecord {
                truth_time_s: t,
                measurement: *m,
                truth_rad,
                fix_quality: fix.map(|f| f.quality),
            });
        }
        let Some(fix) = fix else { continue };
        fixes_produced += 1;
        let tf = to_truth(fix.time_s);
        // Any fix covers the time after it, even one made just before the window or in an
        // exclusion.
        hold.push((tf, tf + config.fix_hold_s));
        if !is_scored(tf, window, &config.exclude_s) {
            continue;
        }
        let Some(p) = truth.position_at(tf) else {
            fixes_without_truth += 1;
            continue;
        };
        let truth_m = [p.x, p.y, p.z];
        let error_m: [f64; 3] = std::array::from_fn(|k| fix.position_m[k] - truth_m[k]);
        let error_3d_m = error_m.iter().map(|e| e * e).sum::<f64>().sqrt();
        fixes.push(FixRecord {
            truth_time_s: tf,
            fix,
            truth_m,
            error_m,
            error_3d_m,
        });
    }

    let mut report = summarise(
        tracker.name(),
        truth.name(),
        config,
        &scored,
        window,
        &fixes,
        &angles,
        fixes_produced,
        fixes_without_truth,
        &hold,
        poses.len(),
    );
    report.fraction_two_lighthouses_fresh =
        (!angles.is_empty()).then(|| two_fresh as f64 / angles.len() as f64);
    report.adaptation = tracker.adaptation().map(|a| AdaptationReport {
        angle_std_deg: a.angle_std_deg[..poses.len().min(a.angle_std_deg.len())].to_vec(),
        motion_models: a.motion_models,
        steady_process_scale: a.steady_process_scale,
    });
    Ok(Evaluation {
        report,
        fixes,
        angles,
    })
}

#[allow(clippy::too_many_arguments)]
fn summarise(
    tracker: &str,
    truth: &str,
    config: &EvalConfig,
    scored: &[(f64, f64)],
    window: (f64, f64),
    fixes: &[FixRecord],
    angles: &[AngleRecord],
    fixes_produced: usize,
    fixes_without_truth: usize,
    hold: &[(f64, f64)],
    lighthouses: usize,
) -> EvalReport {
    let axis = |k: usize| -> Vec<f64> { fixes.iter().map(|f| f.error_m[k].abs()).collect() };
    let per_axis = |f: fn(&[f64]) -> Option<f64>| -> [f64; 3] {
        std::array::from_fn(|k| f(&axis(k)).unwrap_or(f64::NAN))
    };
    let e3: Vec<f64> = fixes.iter().map(|f| f.error_3d_m).collect();
    let nees = NeesStats::of(
        fixes
            .iter()
            .filter_map(|f| f.fix.covariance_m2.as_ref().map(|c| (&f.error_m, c))),
    );

    let angle_streams = (0..2 * lighthouses)
        .map(|i| {
            let stream = AngleStream::from_index(i);
            let errs: Vec<f64> = angles
                .iter()
                .filter(|a| {
                    a.measurement.measurement.lighthouse == stream.lighthouse
                        && a.measurement.measurement.axis == stream.axis
                })
                .filter_map(|a| {
                    a.truth_rad
                        .map(|t| (a.measurement.measurement.angle_rad - t).to_degrees())
                })
                .collect();
            let inliers: Vec<f64> = errs
                .iter()
                .copied()
                .filter(|e| e.abs() <= config.outlier_deg)
                .collect();
            let abs: Vec<f64> = errs.iter().map(|e| e.abs()).collect();
            StreamStats {
                stream: stream.name(),
                measurements: errs.len(),
                rms_deg: rms(&errs),
                outliers: errs.len() - inliers.len(),
                rms_without_outliers_deg: rms(&inliers),
                median_abs_deg: median(&abs),
            }
        })
        .collect();

    let measurements = angles.len();
    let measurements_with_fix = angles.iter().filter(|a| a.fix_quality.is_some()).count();
    let classes = Quality::ALL
        .iter()
        .filter_map(|&class| {
            let of_class: Vec<&FixRecord> =
                fixes.iter().filter(|f| f.fix.quality == class).collect();
            if of_class.is_empty() {
                return None;
            }
            let e3: Vec<f64> = of_class.iter().map(|f| f.error_3d_m).collect();
            let nees = NeesStats::of(
                of_class
                    .iter()
                    .filter_map(|f| f.fix.covariance_m2.as_ref().map(|c| (&f.error_m, c))),
            );
            let with_class = angles
                .iter()
                .filter(|a| a.fix_quality == Some(class))
                .count();
            let stats = ClassStats {
                fixes: of_class.len(),
                mae_m: std::array::from_fn(|k| {
                    mean(
                        &of_class
                            .iter()
                            .map(|f| f.error_m[k].abs())
                            .collect::<Vec<_>>(),
                    )
                    .unwrap_or(f64::NAN)
                }),
                p50_3d_m: percentile(&e3, 50.0),
                p99_3d_m: percentile(&e3, 99.0),
                fraction_measurements: (measurements > 0)
                    .then(|| with_class as f64 / measurements as f64),
                nees,
                nees_mean: nees.map(|n| n.mean),
                nees_in_95: nees.map(|n| n.in_95),
                nees_in_68: nees.map(|n| n.in_68),
            };
            Some((class.name().to_string(), stats))
        })
        .collect();
    let scored_time_s: f64 = scored.iter().map(|(a, b)| b - a).sum();
    let covered = overlap_length(scored, &merge_sorted(hold.iter().copied()));
    EvalReport {
        tracker: tracker.to_string(),
        truth: truth.to_string(),
        window_s: (window.0 <= window.1).then_some([window.0, window.1]),
        exclude_s: config.exclude_s.iter().map(|&(a, b)| [a, b]).collect(),
        fixes: fixes.len(),
        fixes_produced,
        fixes_without_truth,
        mae_m: per_axis(mean),
        median_abs_m: per_axis(median),
        rmse_m: std::array::from_fn(|k| {
            rms(&fixes.iter().map(|f| f.error_m[k]).collect::<Vec<_>>()).unwrap_or(f64::NAN)
        }),
        mean_3d_m: mean(&e3),
        p50_3d_m: percentile(&e3, 50.0),
        p90_3d_m: percentile(&e3, 90.0),
        p99_3d_m: percentile(&e3, 99.0),
        max_3d_m: percentile(&e3, 100.0),
        nees,
        nees_mean: nees.map(|n| n.mean),
        nees_in_95: nees.map(|n| n.in_95),
        nees_in_68: nees.map(|n| n.in_68),
        classes,
        angle_streams,
        measurements,
        measurements_with_fix,
        fraction_measurements_with_fix: (measurements > 0)
            .then(|| measurements_with_fix as f64 / measurements as f64),
        scored_time_s,
        fraction_time_with_fix: (scored_time_s > 0.0).then(|| covered / scored_time_s),
        fix_hold_s: config.fix_hold_s,
        truth_offset_s: config.truth_offset_s,
        truth_time_scale: config.truth_time_scale,
        fraction_two_lighthouses_fresh: None,
        adaptation: None,
        outlier_deg: config.outlier_deg,
    }
}

impl EvalReport {
    /// The report as the paper's table, plain text.
    pub fn to_table(&self) -> String {
        use std::fmt::Write;
        let cm = |v: f64| v * 100.0;
        let opt_cm = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.2}", v * 100.0));
        let opt = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |v| format!("{v:.d$}"));
        let mut s = String::new();
        let _ = writeln!(s, "tracker {}  truth {}", self.tracker, self.truth);
        if let Some([a, b]) = self.window_s {
            let _ = write!(s, "scored window {a:.3} .. {b:.3} s (truth time)");
            for [x, y] in &self.exclude_s {
                let _ = write!(s, ", excluding {x:.3} .. {y:.3}");
            }
            let _ = writeln!(s);
        }
        let _ = writeln!(s, "                         X        Y        Z");
        let _ = writeln!(
            s,
            "MAE (cm)            {:>8.2} {:>8.2} {:>8.2}",
            cm(self.mae_m[0]),
            cm(self.mae_m[1]),
            cm(self.mae_m[2])
        );
        let _ = writeln!(
            s,
            "median |err| (cm)   {:>8.2} {:>8.2} {:>8.2}",
            cm(self.median_abs_m[0]),
            cm(self.median_abs_m[1]),
            cm(self.median_abs_m[2])
        );
        let _ = writeln!(
            s,
            "RMSE (cm)           {:>8.2} {:>8.2} {:>8.2}",
            cm(self.rmse_m[0]),
            cm(self.rmse_m[1]),
            cm(self.rmse_m[2])
        );
        let _ = writeln!(
            s,
            "3D error (cm)       mean {}  p50 {}  p90 {}  p99 {}  max {}",
            opt_cm(self.mean_3d_m),
            opt_cm(self.p50_3d_m),
            opt_cm(self.p90_3d_m),
            opt_cm(self.p99_3d_m),
            opt_cm(self.max_3d_m)
        );
        if let Some(n) = &self.nees {
            let _ = writeln!(
                s,
                "NEES ({} fixes with covariance{}): mean {:.2} (honest: 3), p99 {:.1} (11.3), truth inside \
                 95% ellipsoid {:.1}%, 68% {:.1}%",
                n.fixes,
                if n.invalid > 0 {
                    format!(", {} not positive definite", n.invalid)
                } else {
                    String::new()
                },
                n.mean,
                n.p99,
                n.in_95 * 100.0,
                n.in_68 * 100.0
            );
        }
        for (name, c) in &self.classes {
            let _ = writeln!(
                s,
                "class {:<18} {:>6} fixes ({}) MAE {:.2} / {:.2} / {:.2} cm  p50 {}  p99 {}  NEES {}  in 95% {}",
                name,
                c.fixes,
                c.fraction_measurements.map_or("-".to_string(), |f| format!(
                    "{:.1}% of measurements",
                    f * 100.0
                )),
                cm(c.mae_m[0]),
                cm(c.mae_m[1]),
                cm(c.mae_m[2]),
                opt_cm(c.p50_3d_m),
                opt_cm(c.p99_3d_m),
                opt(c.nees_mean, 2),
                c.nees_in_95
                    .map_or("-".to_string(), |f| format!("{:.1}%", f * 100.0)),
            );
        }
        let _ = writeln!(
            s,
            "angle error (deg)   n      RMS  outliers>{:<3} RMS w/o   median|e|",
            self.outlier_deg
        );
        for a in &self.angle_streams {
            let _ = writeln!(
                s,
                "  {:<6} {:>10} {:>8} {:>12} {:>9} {:>10}",
                a.stream,
                a.measurements,
                opt(a.rms_deg, 2),
                a.outliers,
                opt(a.rms_without_outliers_deg, 2),
                opt(a.median_abs_deg, 2)
            );
        }
        let _ = writeln!(
            s,
            "fixes {} scored ({} produced over the log, {} without truth)",
            self.fixes, self.fixes_produced, self.fixes_without_truth
        );
        let _ = writeln!(
            s,
            "measurements with a fix {} / {} ({})",
            self.measurements_with_fix,
            self.measurements,
            self.fraction_measurements_with_fix
                .map_or("-".to_string(), |f| format!("{:.1}%", f * 100.0))
        );
        if let Some(f) = self.fraction_two_lighthouses_fresh {
            let _ = writeln!(
                s,
                "measurements with two lighthouses fresh (<= {} s): {:.1}%",
                lighthouse_track::DEFAULT_MAX_AGE_S,
                f * 100.0
            );
        }
        let _ = writeln!(
            s,
            "time with a fix (hold {} s) {} of {:.1} s",
            self.fix_hold_s,
            self.fraction_time_with_fix
                .map_or("-".to_string(), |f| format!("{:.1}%", f * 100.0)),
            self.scored_time_s
        );
        if let Some(a) = &self.adaptation {
            let noise: Vec<String> = a
                .angle_std_deg
                .iter()
                .map(|[az, el]| format!("[{az:.3}, {el:.3}]"))
                .collect();
            let _ = write!(s, "adapted angle noise (deg) {}", noise.join(" "));
            if let Some([steady, agile]) = a.motion_models {
                let _ = write!(s, "; motion models steady {steady:.2} agile {agile:.2}");
            }
            if let Some(scale) = a.steady_process_scale {
                let _ = write!(s, "; steady process noise x{scale:.3}");
            }
            let _ = writeln!(s);
        }
        s
    }
}
