//! The time base between a recording and its truth: fitting the truth offset for a given mote
//! clock rate, and measuring how far the truth lags the measurements over the take.
//!
//! A recording's truth time is `mote time * scale - offset` ([`EvalConfig::to_truth_time`]).
//! The seed recordings fix `mote time = mote_ticks / 10.82e6` and a hand-tuned offset. When the
//! mote's real tick rate `f` differs from 10.82 MHz (the take 5 mote runs at ~10.8254 MHz by the
//! lighthouse cadence, `lighthouse_track::ClockEstimator`), the truth drifts against the
//! measurements by `1 - 10.82e6 / f` seconds per second. Re-timing the truth with
//! `scale = 10.82e6 / f` and a re-fitted offset removes that drift. This is a property of the
//! ruler (the truth's time base), not of a tracker: the offset is fitted on the measured angles
//! against the truth angles, as the recordings' own offset was.
use lighthouse_geometry::{LighthousePose, project};

use crate::engine::EvalConfig;
use crate::error::{EvalError, Result};
use crate::input::EvalMeasurement;
use crate::truth::TruthSource;

/// The true angle of `m`'s stream at truth time `t`: the source's own, else the truth position
/// projected through the poses.
fn truth_angle(
    m: &EvalMeasurement,
    t: f64,
    truth: &dyn TruthSource,
    poses: &[LighthousePose],
) -> Option<f64> {
    truth.angle_of(m, t).or_else(|| {
        let (az, el) = project(poses.get(m.measurement.lighthouse)?, &truth.position_at(t)?)?;
        Some(if m.measurement.axis.index() == 0 {
            az
        } else {
            el
        })
    })
}

/// The result of [`fit_truth_offset`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetFit {
    /// The fitted truth offset, seconds.
    pub offset_s: f64,
    /// The objective at the fitted offset: the mean over streams of the median absolute angle
    /// error, degrees.
    pub objective_deg: f64,
    /// The objective at the offset the search started from, degrees.
    pub start_objective_deg: f64,
    /// Measurements that entered the objective at the fitted offset.
    pub measurements: usize,
}

/// Mean over streams of the median |measured - true angle| (degrees) of the measurements whose
/// truth time lies in `window`, errors over `outlier_deg` left out. `None` when no stream has a
/// measurement.
pub fn angle_objective(
    measurements: &[EvalMeasurement],
    truth: &dyn TruthSource,
    poses: &[LighthousePose],
    config: &EvalConfig,
    window: (f64, f64),
) -> Option<(f64, usize)> {
    let mut per_stream: Vec<Vec<f64>> = vec![Vec::new(); 2 * poses.len()];
    for m in measurements {
        let t = config.to_truth_time(m.measurement.time_s);
        if !(t >= window.0 && t <= window.1) {
            continue;
        }
        let lighthouse = m.measurement.lighthouse;
        let axis = m.measurement.axis.index();
        let Some(errors) = per_stream.get_mut(lighthouse * 2 + axis) else {
            continue;
        };
        if let Some(truth_rad) = truth_angle(m, t, truth, poses) {
            let e = (m.measurement.angle_rad - truth_rad).to_degrees().abs();
            if e <= config.outlier_deg {
                errors.push(e);
            }
        }
    }
    let medians: Vec<f64> = per_stream
        .iter_mut()
        .filter(|e| !e.is_empty())
        .map(|e| {
            e.sort_by(f64::total_cmp);
            e[e.len() / 2]
        })
        .collect();
    let n = per_stream.iter().map(Vec::len).sum();
    (!medians.is_empty()).then(|| (medians.iter().sum::<f64>() / medians.len() as f64, n))
}

/// The truth offset that minimises [`angle_objective`] for `config.truth_time_scale`, searched
/// over `start ± half_range_s` (a 1 ms grid, then a 0.05 ms grid around the best), with
/// `start = config.truth_offset_s`. `window` is in truth time.
pub fn fit_truth_offset(
    measurements: &[EvalMeasurement],
    truth: &dyn TruthSource,
    poses: &[LighthousePose],
    config: &EvalConfig,
    window: (f64, f64),
    half_range_s: f64,
) -> Result<OffsetFit> {
    if !(half_range_s.is_finite() && half_range_s > 0.0 && half_range_s <= 10.0) {
        return Err(EvalError::Config(format!(
            "offset search half range {half_range_s} s must be in (0, 10]"
        )));
    }
    let at = |offset_s: f64| {
        let c = EvalConfig {
            truth_offset_s: offset_s,
            ..config.clone()
        };
        angle_objective(measurements, truth, poses, &c, window)
    };
    let start = config.truth_offset_s;
    let (start_objective_deg, _) = at(start).ok_or_else(|| {
        EvalError::Config("no measurement with a truth angle in the window".into())
    })?;
    let mut best = (start, start_objective_deg);
    for (step, half) in [(1e-3, half_range_s), (5e-5, 1e-3)] {
        let centre = best.0;
        let n = (half / step).round() as i64;
        for k in -n..=n {
            let offset = centre + k as f64 * step;
            if let Some((objective, _)) = at(offset)
                && objective < best.1
            {
                best = (offset, objective);
            }
        }
    }
    let measurements_used = at(best.0).map_or(0, |(_, n)| n);
    Ok(OffsetFit {
        offset_s: best.0,
        objective_deg: best.1,
        start_objective_deg,
        measurements: measurements_used,
    })
}

/// The offset that keeps truth time unchanged at mote time `time_s` when the scale changes from
/// `config.truth_time_scale` to `scale` (the starting point of a search at the new scale).
pub fn offset_for_scale(config: &EvalConfig, scale: f64, time_s: f64) -> f64 {
    config.truth_offset_s + time_s * (scale - config.truth_time_scale)
}

/// The lag of the measured angles behind the truth, per stretch of truth time: for each
/// `stretch_s`-long interval, the least-squares `lag` in `error = bias + lag * truth angle rate`
/// over its measurements (rate from the truth angle at ±`dt_s`), with the number of
/// measurements. A truth time base at the wrong rate shows as a lag that drifts linearly.
pub fn lag_profile(
    measurements: &[EvalMeasurement],
    truth: &dyn TruthSource,
    poses: &[LighthousePose],
    config: &EvalConfig,
    window: (f64, f64),
    stretch_s: f64,
) -> Vec<(f64, f64, usize)> {
    const DT_S: f64 = 0.02;
    if !(stretch_s.is_finite() && stretch_s > 0.0) || window.1 <= window.0 {
        return Vec::new();
    }
    let n_stretches = ((window.1 - window.0) / stretch_s).ceil() as usize;
    // Per stretch: sums for the 2-parameter fit (error = b + lag * rate), per stream bias.
    let mut rows: Vec<Vec<(usize, f64, f64)>> = vec![Vec::new(); n_stretches];
    for m in measurements {
        let t = config.to_truth_time(m.measurement.time_s);
        if !(t >= window.0 && t < window.1) {
            continue;
        }
        let (Some(here), Some(before), Some(after)) = (
            truth_angle(m, t, truth, poses),
            truth_angle(m, t - DT_S, truth, poses),
            truth_angle(m, t + DT_S, truth, poses),
        ) else {
            continue;
        };
        let rate = (after - before) / (2.0 * DT_S);
        let error = m.measurement.angle_rad - here;
        if error.to_degrees().abs() > 3.0 || rate.to_degrees().abs() > 200.0 {
            continue;
        }
        let k = (((t - window.0) / stretch_s) as usize).min(n_stretches - 1);
        let stream = m.measurement.lighthouse * 2 + m.measurement.axis.index();
        rows[k].push((stream, rate, error));
    }
    rows.iter()
        .enumerate()
        .filter_map(|(k, r)| {
            let lag = lag_with_stream_biases(r)?;
            Some((window.0 + (k as f64 + 0.5) * stretch_s, lag, r.len()))
        })
        .collect()
}

/// Least-squares lag in `error = bias[stream] + lag * rate` (biases eliminated per stream).
fn lag_with_stream_biases(rows: &[(usize, f64, f64)]) -> Option<f64> {
    let mut sums = [(0.0f64, 0.0f64, 0usize); 16];
    for &(s, rate, error) in rows {
        let e = sums.get_mut(s)?;
        e.0 += rate;
        e.1 += error;
        e.2 += 1;
    }
    let (mut num, mut den) = (0.0, 0.0);
    for &(s, rate, error) in rows {
        let (sr, se, n) = sums[s];
        let r = rate - sr / n as f64;
        num += r * (error - se / n as f64);
        den += r * r;
    }
    (rows.len() >= 20 && den > 0.0).then(|| num / den)
}

/// Least-squares line through a [`lag_profile`] weighted by measurement count: (slope in
/// seconds of lag per second of truth time, lag at t = 0). `None` with fewer than 2 stretches.
pub fn lag_trend(profile: &[(f64, f64, usize)]) -> Option<(f64, f64)> {
    let w: f64 = profile.iter().map(|p| p.2 as f64).sum();
    if profile.len() < 2 || w <= 0.0 {
        return None;
    }
    let mt = profile.iter().map(|p| p.0 * p.2 as f64).sum::<f64>() / w;
    let ml = profile.iter().map(|p| p.1 * p.2 as f64).sum::<f64>() / w;
    let (mut num, mut den) = (0.0, 0.0);
    for &(t, lag, n) in profile {
        num += n as f64 * (t - mt) * (lag - ml);
        den += n as f64 * (t - mt) * (t - mt);
    }
    (den > 0.0).then(|| {
        let slope = num / den;
        (slope, ml - slope * mt)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::truth::TruthFn;
    use lighthouse_geometry::LighthousePose;
    use lighthouse_track::Measurement;
    use nalgebra::{Matrix3, Point3};

    /// A lighthouse 2 m above the origin looking down, and a mote circling below it.
    fn scene() -> (Vec<LighthousePose>, impl Fn(f64) -> Option<Point3<f64>>) {
        let r = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        let pose = LighthousePose::new(r, Point3::new(0.0, 0.0, 2.0)).unwrap();
        let path = |t: f64| {
            Some(Point3::new(
                0.3 * (2.0 * t).cos(),
                0.3 * (2.0 * t).sin(),
                0.0,
            ))
        };
        (vec![pose], path)
    }

    /// Measurements of the circle made at true time `t`, stamped with a mote clock that runs
    /// `ppm` fast and starts at `start_s`.
    fn measurements(
        poses: &[LighthousePose],
        path: &impl Fn(f64) -> Option<Point3<f64>>,
        ppm: f64,
        start_s: f64,
    ) -> Vec<EvalMeasurement> {
        (0..3000)
            .filter_map(|i| {
                let t = i as f64 / 60.0;
                let (az, el) = project(&poses[0], &path(t)?)?;
                let axis = if i % 2 == 0 {
                    lighthouse_proto::Axis::Azimuth
                } else {
                    lighthouse_proto::Axis::Elevation
                };
                Some(EvalMeasurement {
                    measurement: Measurement {
                        lighthouse: 0,
                        axis,
                        angle_rad: if i % 2 == 0 { az } else { el },
                        time_s: start_s + t * (1.0 + ppm * 1e-6),
                    },
                    row: Some(i),
                })
            })
            .collect()
    }

    #[test]
    fn the_offset_fit_finds_the_true_offset_and_the_lag_trend_the_clock_error() {
        let (poses, path) = scene();
        let truth = TruthFn::new("circle", &path);
        // A mote clock 500 ppm fast, started 7.3 s before the truth's zero.
        let m = measurements(&poses, &path, 500.0, 7.3);
        let wrong = EvalConfig {
            truth_offset_s: 7.3 + 0.02,
            ..EvalConfig::default()
        };
        let window = (1.0, 49.0);
        // On the wrong rate the lag drifts by -500 ppm (the measurement's stamp runs ahead).
        let (slope, _) = lag_trend(&lag_profile(&m, &truth, &poses, &wrong, window, 5.0)).unwrap();
        assert!((slope + 500e-6).abs() < 30e-6, "{slope}");
        // At the right scale the fit recovers the offset to the fine grid's step.
        let right = EvalConfig {
            truth_time_scale: 1.0 / (1.0 + 500e-6),
            truth_offset_s: 7.3 / (1.0 + 500e-6) + 0.02,
            ..EvalConfig::default()
        };
        let fit = fit_truth_offset(&m, &truth, &poses, &right, window, 0.1).unwrap();
        assert!(
            (fit.offset_s - 7.3 / (1.0 + 500e-6)).abs() < 1e-4,
            "{fit:?}"
        );
        assert!(
            fit.objective_deg < 0.01 * fit.start_objective_deg,
            "{fit:?}"
        );
        let fitted = EvalConfig {
            truth_offset_s: fit.offset_s,
            ..right.clone()
        };
        let (slope, _) = lag_trend(&lag_profile(&m, &truth, &poses, &fitted, window, 5.0)).unwrap();
        assert!(slope.abs() < 5e-6, "{slope}");
        // Bad search ranges are typed errors.
        assert!(fit_truth_offset(&m, &truth, &poses, &right, window, f64::NAN).is_err());
        assert!(fit_truth_offset(&m, &truth, &poses, &right, (100.0, 200.0), 0.1).is_err());
    }
}
