//! Test-only: the trackers on the real take 5 recording (`shared/data/take5/`), scored the way
//! `lighthouse eval --truth-angles` scores them (truth = each truth-angle stream interpolated at
//! the fix's time, triangulated), so the crate's own tests hold the accuracy goals of issue 6.

use super::scene::take5_poses;
use crate::{Axis, Measurement, Tracker, TrackerConfig, tracker_by_name};
use lighthouse_geometry::triangulate2;

/// `shared/data/take5/` from this crate.
const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/take5/");
/// Seed tick rate (`ticks / 10.82e6` = seconds, shared/data/README.md).
const TICK_HZ: f64 = 10.82e6;
/// Truth time = mote time - this (truth_angles.csv).
const OFFSET_S: f64 = 32.0492;
/// Truth is valid in this window of truth time.
const WINDOW_S: (f64, f64) = (0.0, 123.0);

/// The valid measurements of `angles.csv` in time order.
pub fn measurements() -> Option<Vec<Measurement>> {
    let text = std::fs::read_to_string(format!("{DIR}angles.csv")).ok()?;
    let mut out = Vec::new();
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .filter_map(|f| f.trim().parse().ok())
            .collect();
        if v.len() != 5 || v[4] < 0.0 {
            continue;
        }
        if let Some(stream) = (0..4).find(|&i| v[i] > 0.0 && v[i] < 180.0) {
            out.push(Measurement {
                lighthouse: stream / 2,
                axis: if stream % 2 == 0 {
                    Axis::Azimuth
                } else {
                    Axis::Elevation
                },
                angle_rad: v[stream].to_radians(),
                time_s: v[4] / TICK_HZ,
            });
        }
    }
    out.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    Some(out)
}

/// The truth angle streams (truth time, rad) in the order azA, elA, azB, elB.
pub struct Truth {
    streams: [Vec<(f64, f64)>; 4],
}

impl Truth {
    /// Reads `truth_angles.csv`.
    pub fn load() -> Option<Truth> {
        let text = std::fs::read_to_string(format!("{DIR}truth_angles.csv")).ok()?;
        let mut streams: [Vec<(f64, f64)>; 4] = Default::default();
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            let index = ["azA", "elA", "azB", "elB"]
                .iter()
                .position(|n| *n == f[0])?;
            let t: f64 = f[2].parse().ok()?;
            let truth: f64 = f[4].parse().ok()?;
            streams[index].push((t, truth.to_radians()));
        }
        for s in &mut streams {
            s.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        Some(Truth { streams })
    }

    fn interpolate(stream: &[(f64, f64)], t: f64) -> Option<f64> {
        let i = stream.partition_point(|p| p.0 < t);
        if i == 0 || i == stream.len() {
            return None;
        }
        let (a, b) = (stream[i - 1], stream[i]);
        let w = if b.0 > a.0 {
            (t - a.0) / (b.0 - a.0)
        } else {
            0.0
        };
        Some(a.1 + w * (b.1 - a.1))
    }

    /// The true position at truth time `t`.
    pub fn position(&self, t: f64) -> Option<[f64; 3]> {
        let poses = take5_poses();
        let mut angles = [0.0; 4];
        for (k, s) in self.streams.iter().enumerate() {
            angles[k] = Self::interpolate(s, t)?;
        }
        let p = triangulate2(&poses[0], &poses[1], &angles).ok()?.position;
        Some([p.x, p.y, p.z])
    }
}

/// Scores of one tracker over take 5.
#[derive(Debug, Clone, Copy)]
pub struct Score {
    /// Mean absolute error per axis, m.
    pub mae_m: [f64; 3],
    /// 99th percentile of the 3D error, m.
    pub p99_3d_m: f64,
    /// Median 3D error, m.
    pub p50_3d_m: f64,
    /// Scored fixes.
    pub fixes: usize,
    /// Fraction of valid measurements in the window that got a fix.
    pub fraction_with_fix: f64,
}

/// Runs `tracker` over take 5 and scores it.
pub fn score(tracker: &mut dyn Tracker, measurements: &[Measurement], truth: &Truth) -> Score {
    let mut abs = [0.0; 3];
    let mut errors = Vec::new();
    let (mut in_window, mut with_fix) = (0usize, 0usize);
    for m in measurements {
        let fix = tracker.update(m);
        let t = m.time_s - OFFSET_S;
        if t < WINDOW_S.0 || t > WINDOW_S.1 {
            continue;
        }
        in_window += 1;
        let Some(fix) = fix else { continue };
        with_fix += 1;
        let Some(p) = truth.position(fix.time_s - OFFSET_S) else {
            continue;
        };
        let e = [0, 1, 2].map(|k| fix.position_m[k] - p[k]);
        for k in 0..3 {
            abs[k] += e[k].abs();
        }
        errors.push((e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt());
    }
    errors.sort_by(f64::total_cmp);
    let n = errors.len().max(1) as f64;
    let pct =
        |q: f64| errors[((q * (errors.len() - 1) as f64).round() as usize).min(errors.len() - 1)];
    Score {
        mae_m: abs.map(|a| a / n),
        p99_3d_m: pct(0.99),
        p50_3d_m: pct(0.5),
        fixes: errors.len(),
        fraction_with_fix: with_fix as f64 / in_window.max(1) as f64,
    }
}

/// Runs the named tracker with `config` over take 5 (None when the data is absent).
pub fn run(name: &str, config: &TrackerConfig) -> Option<Score> {
    let measurements = measurements()?;
    let truth = Truth::load()?;
    let mut tracker = tracker_by_name(name, take5_poses(), config).ok()?;
    Some(score(tracker.as_mut(), &measurements, &truth))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The filter's machinery on take 5 with fixed noise (issue 6's configuration: single model,
    /// no adaptation, the per-stream noise measured against take 5's truth, fixes withheld above
    /// 3 cm). A regression test of the filter, not of the defaults: the defaults (adaptive noise
    /// from the 0.5 deg prior, two motion models, every fix published) are scored in
    /// docs/accuracy.md, where on take 5 they do *not* beat fresh-angle DLT overall (issue 14).
    #[test]
    fn take5_figures() {
        let mut config = TrackerConfig::default();
        config.ekf.interacting_models = false;
        config.ekf.adapt_noise = false;
        config.ekf.max_position_std_m = Some(0.03);
        config.ekf.angle_std_deg = Some([[0.36, 0.27], [0.43, 0.93], [0.5, 0.5], [0.5, 0.5]]);
        let mut scores = Vec::new();
        for name in ["latest", "fresh-dlt", "ekf"] {
            let Some(s) = run(name, &config) else {
                eprintln!("take5_figures: shared/data/take5 not found, skipped");
                return;
            };
            scores.push(s);
            eprintln!(
                "take5 {name}: MAE {:.2} / {:.2} / {:.2} cm, p50 {:.2} cm, p99 {:.2} cm, {} fixes, {:.1}% of measurements",
                s.mae_m[0] * 100.0,
                s.mae_m[1] * 100.0,
                s.mae_m[2] * 100.0,
                s.p50_3d_m * 100.0,
                s.p99_3d_m * 100.0,
                s.fixes,
                s.fraction_with_fix * 100.0
            );
        }
        // The EKF beats fresh-angle DLT on every figure while publishing more fixes, and the
        // paper's stale-angle method by far on accuracy.
        let (latest, fresh, ekf) = (scores[0], scores[1], scores[2]);
        for k in 0..3 {
            assert!(
                ekf.mae_m[k] < fresh.mae_m[k],
                "axis {k}: {ekf:?} vs {fresh:?}"
            );
            assert!(
                ekf.mae_m[k] < 0.5 * latest.mae_m[k],
                "axis {k}: {ekf:?} vs {latest:?}"
            );
        }
        assert!(ekf.p99_3d_m < fresh.p99_3d_m && ekf.p99_3d_m < 0.2 * latest.p99_3d_m);
        assert!(ekf.p50_3d_m < fresh.p50_3d_m);
        assert!(ekf.fixes > fresh.fixes + fresh.fixes / 10);
    }
}

#[cfg(test)]
mod sweep {
    //! `cargo test -p lighthouse-track take5_sweep -- --ignored --nocapture` with `Q`, `TAU`,
    //! `GATE`, `HUBER`, `MAXSTD`, `MAXAGE`, `RSCALE`, `RALL` in the environment: the EKF's
    //! sensitivity to its settings on take 5 (for docs/accuracy.md, not used to pick defaults).
    use super::*;

    #[test]
    #[ignore]
    fn take5_sweep() {
        let env = |k: &str, d: f64| {
            std::env::var(k)
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(d)
        };
        let mut config = TrackerConfig::default();
        config.ekf.accel_psd_m2_s3 = env("Q", config.ekf.accel_psd_m2_s3);
        config.ekf.gate_chi2 = env("GATE", config.ekf.gate_chi2);
        config.ekf.huber_sigma = env("HUBER", config.ekf.huber_sigma);
        config.ekf.velocity_decay_s = env("TAU", config.ekf.velocity_decay_s);
        config.ekf.max_position_std_m = std::env::var("MAXSTD").ok().and_then(|v| v.parse().ok());
        config.max_age_s = env("MAXAGE", config.max_age_s);
        config.ekf.init_max_reprojection_deg = env("INIT", config.ekf.init_max_reprojection_deg);
        config.ekf.max_coast_s = env("COAST", config.ekf.max_coast_s);
        let scale = env("RSCALE", 1.0);
        if let Ok(v) = std::env::var("RALL") {
            config.ekf.angle_std_deg = Some([[v.parse::<f64>().unwrap() * scale; 2]; 4]);
        }
        config.ekf.smoother_lag = env("LAG", config.ekf.smoother_lag as f64) as usize;
        let name = std::env::var("TRACKER").unwrap_or_else(|_| "ekf".to_owned());
        let s = run(&name, &config).unwrap();
        eprintln!(
            "sweep {:?}: MAE {:.2} / {:.2} / {:.2} cm, p50 {:.2} cm, p99 {:.2} cm, {} fixes, {:.1}%",
            (
                config.ekf.accel_psd_m2_s3,
                config.ekf.gate_chi2,
                scale,
                config.ekf.velocity_decay_s,
                config.ekf.max_position_std_m
            ),
            s.mae_m[0] * 100.0,
            s.mae_m[1] * 100.0,
            s.mae_m[2] * 100.0,
            s.p50_3d_m * 100.0,
            s.p99_3d_m * 100.0,
            s.fixes,
            s.fraction_with_fix * 100.0
        );
    }
}

#[cfg(test)]
mod big_errors {
    use super::*;

    #[test]
    #[ignore]
    fn take5_big_errors() {
        let ms = measurements().unwrap();
        let truth = Truth::load().unwrap();
        let name = std::env::var("TRACKER").unwrap_or_else(|_| "ekf".to_owned());
        let mut tracker = tracker_by_name(&name, take5_poses(), &TrackerConfig::default()).unwrap();
        let mut runs: Vec<(f64, f64, usize, f64)> = Vec::new();
        for m in &ms {
            let Some(fix) = tracker.update(m) else {
                continue;
            };
            let t = fix.time_s - OFFSET_S;
            if !(0.0..=123.0).contains(&t) {
                continue;
            }
            let Some(p) = truth.position(t) else { continue };
            let e = ((0..3)
                .map(|k| (fix.position_m[k] - p[k]).powi(2))
                .sum::<f64>())
            .sqrt();
            if e > 0.03 {
                match runs.last_mut() {
                    Some(r) if t - r.1 < 0.3 => {
                        r.1 = t;
                        r.2 += 1;
                        r.3 = r.3.max(e);
                    }
                    _ => runs.push((t, t, 1, e)),
                }
            }
        }
        for (a, b, n, e) in runs {
            eprintln!(
                "big {a:7.2}..{b:7.2} s: {n} fixes > 3 cm, max {:.1} cm",
                e * 100.0
            );
        }
    }
}
