//! Engine tests on a synthetic recording (exact angles from take 5's poses) with a tracker
//! defined here, and the paper's figures on the real take 5 (skipped without shared/data).
use std::path::PathBuf;

use lighthouse_data::{AngleStream, read_angle_log, read_poses, read_truth_angles};
use lighthouse_geometry::{LighthousePose, project, triangulate2};
use lighthouse_track::{Fix, LighthouseSet, Measurement, Method, Tracker};
use nalgebra::Point3;

use crate::*;

fn poses() -> Vec<LighthousePose> {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/testdata/take5_lighthouses.json");
    to_geometry_poses(&read_poses(path).unwrap()).unwrap()
}

/// A minimal "latest angle of each stream" DLT tracker for two lighthouses (test only: the
/// real ones live in lighthouse-track).
struct TestLatest {
    poses: Vec<LighthousePose>,
    latest: [Option<(f64, f64)>; 4],
}

impl Tracker for TestLatest {
    fn name(&self) -> &'static str {
        "test-latest"
    }
    fn update(&mut self, m: &Measurement) -> Option<Fix> {
        let i = AngleStream::new(m.lighthouse, m.axis).index();
        *self.latest.get_mut(i)? = Some((m.angle_rad, m.time_s));
        let a: [(f64, f64); 4] = [
            self.latest[0]?,
            self.latest[1]?,
            self.latest[2]?,
            self.latest[3]?,
        ];
        let t = triangulate2(&self.poses[0], &self.poses[1], &a.map(|x| x.0)).ok()?;
        let mut lighthouses = LighthouseSet::default();
        lighthouses.insert(0);
        lighthouses.insert(1);
        Some(Fix {
            time_s: m.time_s,
            position_m: [t.position.x, t.position.y, t.position.z],
            covariance_m2: None,
            method: Method::Dlt,
            reprojection_rms_deg: Some(t.reprojection_rms_deg),
            ray_distance_m: t.ray_distance_m,
            max_age_s: a.iter().map(|x| m.time_s - x.1).fold(0.0, f64::max),
            lighthouses,
            quality: lighthouse_track::Quality::Coarse,
        })
    }
    fn reset(&mut self) {
        self.latest = [None; 4];
    }
    // Test double of the engine tests: no factory calibration (their inputs have none).
    fn set_factory_calibration(
        &mut self,
        _lighthouse: usize,
        _calibration: Option<lighthouse_geometry::FactoryCalibration>,
    ) {
    }
}

fn tracker() -> TestLatest {
    TestLatest {
        poses: poses(),
        latest: [None; 4],
    }
}

/// A mote on a circle of radius `r` (m) around (0.55, 1.0, 0.8), period 4 s.
fn circle(r: f64) -> impl Fn(f64) -> Option<Point3<f64>> {
    move |t: f64| {
        let w = std::f64::consts::TAU / 4.0;
        Some(Point3::new(
            0.55 + r * (w * t).cos(),
            1.0 + r * (w * t).sin(),
            0.8,
        ))
    }
}

/// Exact measurements of `truth` every `dt` (streams in turn), on a mote clock `offset` ahead of
/// truth time, for `n` measurements.
fn synth(
    truth: &dyn Fn(f64) -> Option<Point3<f64>>,
    offset: f64,
    dt: f64,
    n: usize,
) -> Vec<EvalMeasurement> {
    let poses = poses();
    (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            let s = AngleStream::from_index(k % 4);
            let (az, el) = project(&poses[s.lighthouse], &truth(t).unwrap()).unwrap();
            EvalMeasurement {
                measurement: Measurement {
                    lighthouse: s.lighthouse,
                    axis: s.axis,
                    angle_rad: if s.axis.index() == 0 { az } else { el },
                    time_s: t + offset,
                },
                row: Some(k),
            }
        })
        .collect()
}

#[test]
fn static_mote_is_exact_and_counts_are_right() {
    let truth = TruthFn::new("sim", circle(0.0));
    let m = synth(&circle(0.0), 100.0, 0.01, 400);
    let config = EvalConfig {
        truth_offset_s: 100.0,
        ..Default::default()
    };
    let e = evaluate(&mut tracker(), &m, &truth, &poses(), &config).unwrap();
    let r = &e.report;
    // The first three measurements cannot give a fix (not all four streams seen yet).
    assert_eq!(r.fixes_produced, 397);
    assert_eq!(r.fixes, 397);
    assert_eq!(r.measurements, 400);
    assert_eq!(r.measurements_with_fix, 397);
    assert!(r.mae_m.iter().all(|v| *v < 1e-9), "{:?}", r.mae_m);
    assert!(r.p99_3d_m.unwrap() < 1e-9);
    assert_eq!(r.angle_streams.len(), 4);
    for s in &r.angle_streams {
        assert_eq!(s.measurements, 100);
        assert_eq!(s.outliers, 0);
        assert!(s.rms_deg.unwrap() < 1e-9, "{s:?}");
    }
    // Scored time 0 .. 3.99 s; no fix before 0.03 s: coverage (3.99 - 0.03) / 3.99.
    assert!((r.scored_time_s - 3.99).abs() < 1e-9);
    let f = r.fraction_time_with_fix.unwrap();
    assert!((f - 3.96 / 3.99).abs() < 1e-9, "{f}");
    assert_eq!(e.fixes.len(), 397);
    assert!((e.fixes[0].truth_time_s - 0.03).abs() < 1e-12);
}

#[test]
fn stale_angles_on_a_moving_mote_give_errors_that_shrink_with_the_rate() {
    let truth = TruthFn::new("sim", circle(0.2));
    let config = EvalConfig::default();
    let slow = evaluate(
        &mut tracker(),
        &synth(&circle(0.2), 0.0, 0.033, 400),
        &truth,
        &poses(),
        &config,
    )
    .unwrap();
    let fast = evaluate(
        &mut tracker(),
        &synth(&circle(0.2), 0.0, 0.0033, 4000),
        &truth,
        &poses(),
        &config,
    )
    .unwrap();
    let e_slow = slow.report.mae_m[0];
    let e_fast = fast.report.mae_m[0];
    assert!(
        e_slow > 1e-3,
        "stale angles at 30 Hz per stream must cost mm: {e_slow}"
    );
    assert!(e_fast < e_slow / 5.0, "{e_fast} vs {e_slow}");
    // The error of every fix is fix - truth at the fix's time.
    for f in &slow.fixes {
        let p = circle(0.2)(f.truth_time_s).unwrap();
        assert!((f.truth_m[0] - p.x).abs() < 1e-12);
        assert!((f.error_m[1] - (f.fix.position_m[1] - p.y)).abs() < 1e-12);
    }
}

#[test]
fn window_and_exclusions_limit_what_is_scored() {
    let truth = TruthFn::new("sim", circle(0.0)).with_window(0.0, 3.0);
    let m = synth(&circle(0.0), 0.0, 0.01, 400);
    let config = EvalConfig {
        window_s: Some((1.0, 10.0)),
        exclude_s: vec![(2.0, 2.5)],
        ..Default::default()
    };
    let e = evaluate(&mut tracker(), &m, &truth, &poses(), &config).unwrap();
    let r = &e.report;
    assert_eq!(r.window_s, Some([1.0, 3.0]));
    assert!((r.scored_time_s - 1.5).abs() < 1e-9);
    // Truth times 1.00..=1.99 and 2.51..=3.00 (the exclusion is closed: 2.00 and 2.50 are out).
    // Measurement times are k * 0.01, so count them the same way the engine does.
    let expected = m
        .iter()
        .map(|x| x.measurement.time_s)
        .filter(|t| (1.0..=3.0).contains(t) && !(2.0..=2.5).contains(t))
        .count();
    assert_eq!(r.measurements, expected);
    assert_eq!(r.fixes, expected);
    assert!(
        e.fixes
            .iter()
            .all(|f| f.truth_time_s >= 1.0 && f.truth_time_s <= 3.0)
    );
    assert!(
        e.fixes
            .iter()
            .all(|f| !(2.0..=2.5).contains(&f.truth_time_s))
    );
    assert!((r.fraction_time_with_fix.unwrap() - 1.0).abs() < 1e-9);
}

#[test]
fn angle_outliers_are_counted_and_removed() {
    let truth = TruthFn::new("sim", circle(0.0));
    let mut m = synth(&circle(0.0), 0.0, 0.01, 400);
    // 12 deg and 5 deg errors on stream elB (index 3): k = 3, 7, 11, ...
    let mut n_big = 0;
    for (j, x) in m.iter_mut().filter(|x| x.row.unwrap() % 4 == 3).enumerate() {
        if j % 10 == 0 {
            x.measurement.angle_rad += 12f64.to_radians();
            n_big += 1;
        } else if j % 10 == 5 {
            x.measurement.angle_rad -= 5f64.to_radians();
        }
    }
    let e = evaluate(&mut tracker(), &m, &truth, &poses(), &EvalConfig::default()).unwrap();
    let s = &e.report.angle_streams[3];
    assert_eq!(s.stream, "elB");
    assert_eq!(s.outliers, n_big);
    let n = s.measurements as f64;
    let expect_all = ((n_big as f64 * 144.0 + 10.0 * 25.0) / n).sqrt();
    let expect_in = ((10.0 * 25.0) / (n - n_big as f64)).sqrt();
    assert!((s.rms_deg.unwrap() - expect_all).abs() < 1e-6, "{s:?}");
    assert!(
        (s.rms_without_outliers_deg.unwrap() - expect_in).abs() < 1e-6,
        "{s:?}"
    );
    assert_eq!(e.report.angle_streams[0].outliers, 0);
    // The fixes suffer from the bad angles.
    assert!(e.report.max_3d_m.unwrap() > 0.05);
}

#[test]
fn truth_angles_source_triangulates_interpolated_truth() {
    // Truth angles of a moving mote sampled at 30 Hz per stream; asking between samples gives
    // the triangulation of the interpolated angles, close to the true path.
    let path = circle(0.1);
    let poses = poses();
    let mut rows = Vec::new();
    for k in 0..400 {
        let t = k as f64 * 0.0083;
        let s = AngleStream::from_index(k % 4);
        let (az, el) = project(&poses[s.lighthouse], &path(t).unwrap()).unwrap();
        let a = if s.axis.index() == 0 { az } else { el };
        rows.push(lighthouse_data::TruthAngle {
            line: k + 2,
            stream: s,
            row: k,
            time_s: t,
            measured_deg: a.to_degrees(),
            truth_deg: a.to_degrees(),
        });
    }
    let src = TruthAngleSource::new(&rows, &poses, Some((0.0, 3.0))).unwrap();
    // Each stream is sampled every 4 x 8.3 ms: that is the span the truth is interpolated over.
    let span = src.interpolation_span_s(1.0).unwrap();
    assert!((span - 4.0 * 0.0083).abs() < 1e-9, "{span}");
    assert_eq!(
        src.interpolation_span_s(-1.0),
        None,
        "before the first sample"
    );
    // A stream that misses 1.0..2.0 s stretches the span there, and only there.
    let gappy: Vec<_> = rows
        .iter()
        .filter(|r| !(r.stream.index() == 1 && r.time_s > 1.0 && r.time_s < 2.0))
        .cloned()
        .collect();
    let gappy = TruthAngleSource::new(&gappy, &poses, None).unwrap();
    assert!(gappy.interpolation_span_s(1.5).unwrap() > 0.99);
    assert!(gappy.interpolation_span_s(2.5).unwrap() < 0.034);
    for t in [0.5, 1.0, 2.2] {
        let p = src.position_at(t).unwrap();
        assert!((p - path(t).unwrap()).norm() < 1e-3, "{t}: {p}");
    }
    assert_eq!(src.valid_window(), Some((0.0, 3.0)));
    let m = EvalMeasurement {
        measurement: Measurement {
            lighthouse: 0,
            axis: lighthouse_data::AngleStream::from_index(0).axis,
            angle_rad: 1.0,
            time_s: 0.0,
        },
        row: Some(4),
    };
    // Asked at its row's own time: the file's value for the row.
    let own = src.angle_of(&m, rows[4].time_s).unwrap();
    assert!((own - rows[4].truth_deg.to_radians()).abs() < 1e-15);
    // Asked at another time (a re-timed truth): the stream interpolated there, here between
    // rows 4 and 8 (the next sample of the same stream).
    let t = rows[4].time_s + 0.25 * (rows[8].time_s - rows[4].time_s);
    let expected = 0.75 * rows[4].truth_deg.to_radians() + 0.25 * rows[8].truth_deg.to_radians();
    assert!((src.angle_of(&m, t).unwrap() - expected).abs() < 1e-12);
    assert!((src.angle_of(&m, t).unwrap() - own).abs() > 1e-6);
}

#[test]
fn optitrack_truth_with_offset_and_gaps() {
    // A 60 Hz take of the circle in truth time 0..5 s with tracking lost in 2.0..2.5 s; the
    // mote clock runs 52.409 s ahead of it.
    let path = circle(0.1);
    let frames: Vec<lighthouse_data::MotiveFrame> = (0..300)
        .map(|k| k as f64 / 60.0)
        .filter(|t| !(2.0..2.5).contains(t))
        .enumerate()
        .map(|(i, t)| {
            let p = path(t).unwrap();
            lighthouse_data::MotiveFrame {
                line: i + 8,
                frame: i as u64,
                time_s: t,
                position_m: [p.x, p.y, p.z],
                rotation_xyzw: None,
                marker_error_m: None,
            }
        })
        .collect();
    let take = lighthouse_data::MotiveTake {
        metadata: vec![],
        rigid_body: "scum".into(),
        frames,
        skipped_empty: 30,
    };
    let truth = MotiveTruth::new(take, MotiveTruth::DEFAULT_MAX_GAP_S);
    let m = synth(&path, TAKE3_OPTITRACK_OFFSET_S, 0.002, 3000);
    let config = EvalConfig {
        truth_offset_s: TAKE3_OPTITRACK_OFFSET_S,
        ..Default::default()
    };
    let e = evaluate(&mut tracker(), &m, &truth, &poses(), &config).unwrap();
    let r = &e.report;
    // The take ends at 299/60 s, the data at 5.998 s: the window is the take's.
    assert_eq!(r.window_s, Some([0.0, 299.0 / 60.0]));
    // Fixes in the tracking gap have no truth and are counted, not scored.
    assert!(r.fixes_without_truth > 200, "{}", r.fixes_without_truth);
    assert!(
        e.fixes
            .iter()
            .all(|f| !(2.0..2.5).contains(&f.truth_time_s))
    );
    // Linear interpolation of a 60 Hz circle of 10 cm radius: sub-millimetre truth error, and
    // the fast (500 Hz) stale-angle error is small too.
    assert!(r.p99_3d_m.unwrap() < 2e-3, "{:?}", r.p99_3d_m);
}

#[test]
fn truth_file_must_belong_to_the_log() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../data/testdata");
    let block = read_angle_log(dir.join("take5_block_angles.csv")).unwrap();
    let block_truth = read_truth_angles(dir.join("take5_block_truth.csv")).unwrap();
    check_truth_matches_log(&block_truth, &block).unwrap();
    let other_truth = read_truth_angles(dir.join("take5_truth_excerpt.csv")).unwrap();
    let err = check_truth_matches_log(&other_truth, &block)
        .unwrap_err()
        .to_string();
    assert!(err.contains("truth angles line 2: row 2132"), "{err}");
    let mut shifted = block_truth.clone();
    shifted[0].row += 1;
    assert!(check_truth_matches_log(&shifted, &block).is_err());
}

fn shared(rel: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(rel);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("SKIPPED: {} not found (shared/data absent)", p.display());
        None
    }
}

/// A DLT on the latest of each angle that, like the numpy reference, takes every angle as it
/// comes (even outside (0, 180) deg) and solves the homogeneous 4x4 system by SVD. Test only.
struct NumpyLatest {
    poses: Vec<LighthousePose>,
    latest: [Option<f64>; 4],
}

impl Tracker for NumpyLatest {
    fn name(&self) -> &'static str {
        "numpy-latest"
    }
    fn update(&mut self, m: &Measurement) -> Option<Fix> {
        let i = AngleStream::new(m.lighthouse, m.axis).index();
        *self.latest.get_mut(i)? = Some(m.angle_rad);
        let mut rows = Vec::with_capacity(4);
        for (k, angle) in self.latest.iter().enumerate() {
            let s = AngleStream::from_index(k);
            let p = self.poses[s.lighthouse].projection_matrix();
            let u = lighthouse_geometry::angle_to_image((*angle)?);
            rows.push(p.row(2) * u - p.row(s.axis.index()));
        }
        let svd = nalgebra::Matrix4::from_rows(&rows).svd(false, true);
        let v_t = svd.v_t?;
        let (smallest, _) = svd
            .singular_values
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        let v = v_t.row(smallest);
        Some(Fix {
            time_s: m.time_s,
            position_m: [v[0] / v[3], v[1] / v[3], v[2] / v[3]],
            covariance_m2: None,
            method: Method::Dlt,
            reprojection_rms_deg: None,
            ray_distance_m: None,
            max_age_s: 0.0,
            lighthouses: LighthouseSet(0b11),
            quality: lighthouse_track::Quality::Coarse,
        })
    }
    fn reset(&mut self) {
        self.latest = [None; 4];
    }
    // Test double of the engine tests: no factory calibration (their inputs have none).
    fn set_factory_calibration(
        &mut self,
        _lighthouse: usize,
        _calibration: Option<lighthouse_geometry::FactoryCalibration>,
    ) {
    }
}

/// numpy's figures for the paper's method on take 5 (FACTS.md section 5): MAE X/Y/Z, m.
const NUMPY_MAE_M: [f64; 3] = [0.0189, 0.0140, 0.0547];

struct Take5 {
    poses: Vec<LighthousePose>,
    rows: Vec<lighthouse_data::AngleRow>,
    truth: TruthAngleSource,
}

fn take5() -> Option<Take5> {
    let (Some(a), Some(p), Some(t)) = (
        shared("take5/angles.csv"),
        shared("take5/lighthouses.json"),
        shared("take5/truth_angles.csv"),
    ) else {
        return None;
    };
    let poses = to_geometry_poses(&read_poses(p).unwrap()).unwrap();
    let rows = read_angle_log(a).unwrap();
    let truth_rows = read_truth_angles(t).unwrap();
    check_truth_matches_log(&truth_rows, &rows).unwrap();
    let truth = TruthAngleSource::new(
        &truth_rows,
        &poses,
        Some(lighthouse_data::truth::TAKE5_TRUTH_WINDOW_S),
    )
    .unwrap();
    Some(Take5 { poses, rows, truth })
}

/// Issue 3's "done means", explained: numpy's 1.89 / 1.40 / 5.47 cm (5056 fixes, p99 104 cm)
/// are reproduced to within 10% (in fact 0.1%) by this engine's truth (each truth angle stream
/// interpolated at the fix's time, triangulated) once the reference's two conventions are
/// used: the out-of-range angles (195, 380, 577 deg...) are fed to the DLT as if valid, and
/// the scored window is [1, 122] s of truth time.
#[test]
fn take5_numpy_reference_is_reproduced_with_its_conventions() {
    let Some(d) = take5() else { return };
    let m: Vec<EvalMeasurement> = d
        .rows
        .iter()
        .filter(|r| {
            matches!(
                r.status,
                lighthouse_data::RowStatus::Valid | lighthouse_data::RowStatus::AngleOutOfRange
            )
        })
        .filter_map(|r| {
            let a = r.angle?;
            Some(EvalMeasurement {
                measurement: Measurement {
                    lighthouse: a.stream.lighthouse,
                    axis: a.stream.axis,
                    angle_rad: a.rad,
                    time_s: r.mote_ticks / lighthouse_data::angles::SEED_TICK_HZ,
                },
                row: Some(r.index),
            })
        })
        .collect();
    let config = EvalConfig {
        truth_offset_s: lighthouse_data::truth::TAKE5_TIME_OFFSET_S,
        window_s: Some((1.0, 122.0)),
        ..Default::default()
    };
    let mut tracker = NumpyLatest {
        poses: d.poses.clone(),
        latest: [None; 4],
    };
    let r = evaluate(&mut tracker, &m, &d.truth, &d.poses, &config)
        .unwrap()
        .report;
    eprintln!("{}", r.to_table());
    for (k, numpy) in NUMPY_MAE_M.iter().enumerate() {
        let rel = (r.mae_m[k] - numpy).abs() / numpy;
        assert!(
            rel <= 0.10,
            "axis {k}: MAE {} m vs numpy {numpy} m",
            r.mae_m[k]
        );
    }
    assert_eq!(r.fixes, 5056, "numpy's fix count");
    let p99 = r.p99_3d_m.unwrap();
    assert!(
        (p99 - 1.04).abs() / 1.04 <= 0.10,
        "p99 {p99} m vs numpy 1.04 m"
    );
}

/// The paper's method done right (the track engineer's `latest`: invalid angles refused): on
/// take 5's valid rows over the whole truth window it beats numpy's figures on every axis,
/// and nearly every valid measurement gives a fix.
#[test]
fn take5_latest_on_valid_rows_beats_the_numpy_reference() {
    let Some(d) = take5() else { return };
    let m = measurements_from_log(&d.rows, lighthouse_data::angles::SEED_TICK_HZ);
    let mut tracker = lighthouse_track::tracker_by_name(
        "latest",
        d.poses.clone(),
        &lighthouse_track::TrackerConfig::default(),
    )
    .unwrap();
    let config = EvalConfig {
        truth_offset_s: lighthouse_data::truth::TAKE5_TIME_OFFSET_S,
        ..Default::default()
    };
    let r = evaluate(tracker.as_mut(), &m, &d.truth, &d.poses, &config)
        .unwrap()
        .report;
    eprintln!("{}", r.to_table());
    assert_eq!(r.window_s, Some([0.0, 123.0]));
    for (k, numpy) in NUMPY_MAE_M.iter().enumerate() {
        assert!(r.mae_m[k] < *numpy, "axis {k}: {} m", r.mae_m[k]);
    }
    assert!(r.fraction_measurements_with_fix.unwrap() > 0.99);
    // Staleness still dominates: the 99th percentile is tens of centimetres (FACTS.md section 5).
    assert!(r.p99_3d_m.unwrap() > 0.2);
}

/// The truth's time base (docs/accuracy.md, "The truth's clock"): take 5's truth assumes a
/// 10.82 MHz mote clock; lighthouse-track's clock estimate puts the mote at ~10.8254 MHz from
/// the lighthouse cadence alone (`clock::take5::take5_rate`). On the file's time base the
/// measured angles lag the truth by an amount that drifts by ~-4.6 ms per 10 s (-460 ppm);
/// re-timed to the estimated rate (offset re-fitted) the drift vanishes and the angle errors
/// shrink.
#[test]
fn take5_truth_time_base_drifts_at_the_clock_error() {
    use crate::timing::{fit_truth_offset, lag_profile, lag_trend, offset_for_scale};
    let Some(d) = take5() else { return };
    let m = measurements_from_log(&d.rows, lighthouse_data::angles::SEED_TICK_HZ);
    let window = lighthouse_data::truth::TAKE5_TRUTH_WINDOW_S;
    let file = EvalConfig {
        truth_offset_s: lighthouse_data::truth::TAKE5_TIME_OFFSET_S,
        ..Default::default()
    };
    let file_fit = fit_truth_offset(&m, &d.truth, &d.poses, &file, window, 0.25).unwrap();
    // The recording's hand-tuned offset is (nearly) the best one for its own clock rate.
    assert!(
        (file_fit.offset_s - file.truth_offset_s).abs() < 0.01,
        "{file_fit:?}"
    );
    let file_fitted = EvalConfig {
        truth_offset_s: file_fit.offset_s,
        ..file.clone()
    };
    let (file_slope, _) = lag_trend(&lag_profile(
        &m,
        &d.truth,
        &d.poses,
        &file_fitted,
        window,
        10.0,
    ))
    .unwrap();

    let scale = lighthouse_data::angles::SEED_TICK_HZ / 10.8254e6;
    let mid = m[m.len() / 2].measurement.time_s;
    let retimed = EvalConfig {
        truth_offset_s: offset_for_scale(&file, scale, mid),
        truth_time_scale: scale,
        ..file.clone()
    };
    let fit = fit_truth_offset(&m, &d.truth, &d.poses, &retimed, window, 0.25).unwrap();
    let retimed = EvalConfig {
        truth_offset_s: fit.offset_s,
        ..retimed
    };
    let (slope, _) =
        lag_trend(&lag_profile(&m, &d.truth, &d.poses, &retimed, window, 10.0)).unwrap();
    eprintln!(
        "file time base: offset {:.5} s, objective {:.4} deg, lag trend {:+.2} ms/10 s; \
         re-timed to 10.8254 MHz: offset {:.5} s, objective {:.4} deg, lag trend {:+.2} ms/10 s",
        file_fit.offset_s,
        file_fit.objective_deg,
        file_slope * 1e4,
        fit.offset_s,
        fit.objective_deg,
        slope * 1e4
    );
    // -460 ppm measured; the clock estimate's +499 ppm predicts -499.
    assert!(
        (-6e-4..-3e-4).contains(&file_slope),
        "file lag trend {file_slope}"
    );
    assert!(slope.abs() < 1e-4, "re-timed lag trend {slope}");
    assert!(
        fit.objective_deg < 0.95 * file_fit.objective_deg,
        "{fit:?} vs {file_fit:?}"
    );
}

/// The attack scenario (config/scenario-attack.toml, 8 s): with keys, the spoofer's and the
/// replayer's frames are all refused, by reason, and none of their reports reaches the
/// measurements; without keys the same attack gets through (the check can fail).
#[test]
fn with_keys_no_forged_or_replayed_report_reaches_the_tracker() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/scenario-attack.toml");
    let scenario = lighthouse_sim::Scenario::load(&path).unwrap();
    assert!(scenario.security.keys && scenario.attackers.len() == 2);
    let run = crate::sim::SimRun {
        seed: 1,
        duration_s: 8.0,
        mote: 0,
    };
    let secured = crate::sim::run(scenario.clone(), &run).unwrap();
    let t = secured.security;
    assert!(
        t.forged_frames_sent > 50 && t.replayed_frames_sent > 100,
        "{t:?}"
    );
    assert_eq!(t.forged_reports_tracked, 0, "{t:?}");
    assert_eq!(t.duplicate_reports, 0, "{t:?}");
    // half the forgeries are unsecured, half under the attacker's key; the replays are stale
    assert!(t.unsecured_refused > 20 && t.bad_mic > 20, "{t:?}");
    assert!(t.replayed > 100, "{t:?}");
    assert!(t.unknown_key == 0, "{t:?}");
    assert!(
        secured.reports > 700,
        "the victim is still heard: {}",
        secured.reports
    );

    let mut open = scenario;
    open.security.keys = false;
    let unsecured = crate::sim::run(open, &run).unwrap();
    let u = unsecured.security;
    assert!(u.forged_reports_tracked > 100, "{u:?}");
    assert!(u.duplicate_reports > 100, "{u:?}");
}

/// A tracker that claims a fixed isotropic covariance for every fix of the inner one.
struct Claiming<T> {
    inner: T,
    std_m: f64,
}

impl<T: Tracker> Tracker for Claiming<T> {
    fn name(&self) -> &'static str {
        "claiming"
    }
    fn update(&mut self, m: &Measurement) -> Option<Fix> {
        let v = self.std_m * self.std_m;
        self.inner.update(m).map(|f| Fix {
            covariance_m2: Some([[v, 0.0, 0.0], [0.0, v, 0.0], [0.0, 0.0, v]]),
            ..f
        })
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    fn set_factory_calibration(
        &mut self,
        lighthouse: usize,
        calibration: Option<lighthouse_geometry::FactoryCalibration>,
    ) {
        self.inner.set_factory_calibration(lighthouse, calibration);
    }
}

#[test]
fn nees_is_reported_for_fixes_with_a_covariance() {
    // A moving mote and stale angles: errors of a few millimetres.
    let truth = TruthFn::new("sim", circle(0.2));
    let m = synth(&circle(0.2), 100.0, 0.01, 400);
    let config = EvalConfig {
        truth_offset_s: 100.0,
        ..Default::default()
    };
    let plain = evaluate(&mut tracker(), &m, &truth, &poses(), &config).unwrap();
    assert!(plain.report.nees.is_none() && plain.report.nees_mean.is_none());
    let std_m = 0.002;
    let mut claiming = Claiming {
        inner: tracker(),
        std_m,
    };
    let e = evaluate(&mut claiming, &m, &truth, &poses(), &config).unwrap();
    let n = e.report.nees.expect("NEES figures");
    assert_eq!(n.fixes, e.report.fixes);
    let expected: Vec<f64> = e
        .fixes
        .iter()
        .map(|f| f.error_m.iter().map(|x| x * x).sum::<f64>() / (std_m * std_m))
        .collect();
    let mean = expected.iter().sum::<f64>() / expected.len() as f64;
    assert!(
        (n.mean - mean).abs() < 1e-9 * mean.max(1.0),
        "{n:?} vs {mean}"
    );
    let inside = expected.iter().filter(|v| **v <= 7.815).count() as f64 / expected.len() as f64;
    assert!((n.in_95 - inside).abs() < 1e-12);
    assert_eq!(e.report.nees_mean, Some(n.mean));
    assert_eq!(e.report.nees_in_95, Some(n.in_95));
    assert_eq!(e.report.nees_in_68, Some(n.in_68));
    assert!(
        e.report.to_table().contains("NEES ("),
        "{}",
        e.report.to_table()
    );
}

/// Issue 14's simulated receivers of other kinds (config/scenario-drone.toml: 0.03 deg on a
/// drone's 0.5 m/s lawn-mower passes; config/scenario-noisy-hand.toml: 1 deg, hand-held), 30 s
/// each, the default trackers: `ekf` beats `fresh-dlt` on MAE per axis and p99 and publishes a
/// pose for at least as many measurements; on the drone its MAE is at most 0.8x per axis with
/// a pose for >= 98% of the measurements; on the noisy receiver its covariance is honest.
#[test]
fn the_default_ekf_adapts_to_a_low_noise_drone_and_a_noisy_hand_held_receiver() {
    let score = |file: &str, tracker: lighthouse_track::TrackerKind| {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../config")
            .join(file);
        let scenario = lighthouse_sim::Scenario::load(&path).unwrap();
        let run = crate::sim::SimRun {
            seed: 1,
            duration_s: 30.0,
            mote: 0,
        };
        let source = crate::sim::run(scenario, &run).unwrap();
        let mut t = tracker
            .build(
                source.poses.clone(),
                &lighthouse_track::TrackerConfig::default(),
            )
            .unwrap();
        let config = EvalConfig {
            truth_offset_s: source.truth.offset_s(),
            ..EvalConfig::default()
        };
        evaluate(
            t.as_mut(),
            &source.measurements,
            &source.truth,
            &source.poses,
            &config,
        )
        .unwrap()
    };
    use lighthouse_track::TrackerKind::{Ekf, FreshDlt};
    let mut adapted = Vec::new();
    for file in ["scenario-drone.toml", "scenario-noisy-hand.toml"] {
        let (ekf_run, dlt_run) = (score(file, Ekf), score(file, FreshDlt));
        // Like for like: over the measurements both fixed, the ekf is better too.
        let paired = crate::paired::paired(&ekf_run, &dlt_run);
        assert!(paired.common > 1000, "{file}: {paired:?}");
        for k in 0..3 {
            assert!(
                paired.this.mae_m[k] < paired.other.mae_m[k],
                "{file} axis {k}: {paired:?}"
            );
        }
        let (ekf, dlt) = (ekf_run.report, dlt_run.report);
        assert!(dlt.adaptation.is_none(), "fresh-dlt adapts nothing");
        adapted.push(
            ekf.adaptation
                .clone()
                .expect("the ekf reports its adaptation"),
        );
        eprintln!(
            "{file}: ekf MAE {:?} p99 {:?} fix {:?} NEES {:?}; fresh-dlt MAE {:?} p99 {:?} fix {:?}",
            ekf.mae_m,
            ekf.p99_3d_m,
            ekf.fraction_measurements_with_fix,
            ekf.nees_mean,
            dlt.mae_m,
            dlt.p99_3d_m,
            dlt.fraction_measurements_with_fix
        );
        for k in 0..3 {
            assert!(ekf.mae_m[k] < dlt.mae_m[k], "{file} axis {k}");
        }
        assert!(ekf.p99_3d_m.unwrap() < dlt.p99_3d_m.unwrap(), "{file}");
        assert!(
            ekf.measurements_with_fix >= dlt.measurements_with_fix,
            "{file}"
        );
        assert!(ekf.classes.contains_key("good"), "{file}");
        if file == "scenario-drone.toml" {
            for k in 0..3 {
                assert!(ekf.mae_m[k] <= 0.8 * dlt.mae_m[k], "{file} axis {k}");
            }
            assert!(ekf.fraction_measurements_with_fix.unwrap() >= 0.98);
        } else {
            let n = ekf.nees.unwrap();
            assert!((2.4..3.8).contains(&n.mean), "{n:?}");
            assert!((0.90..0.98).contains(&n.in_95), "{n:?}");
        }
    }
    // The report says what each receiver's noise was taken to be: the 1 deg receiver's near
    // 1 deg, every stream of the 0.03 deg one far below it (manoeuvres the steady model does
    // not cover are booked as noise too, so not down to 0.03).
    let (drone, noisy) = (&adapted[0], &adapted[1]);
    for (d, n) in drone.angle_std_deg.iter().zip(&noisy.angle_std_deg) {
        for k in 0..2 {
            assert!((0.7..1.4).contains(&n[k]), "{noisy:?}");
            assert!(d[k] < 0.3 && d[k] < 0.5 * n[k], "{drone:?}");
        }
    }
}

/// The share of measurements with two lighthouses fresh counts those at which both had an
/// angle within 0.1 s, the measurement itself included.
#[test]
fn the_share_with_two_lighthouses_fresh_bounds_what_a_tracker_can_observe() {
    let truth = TruthFn::new("sim", circle(0.0));
    // Streams in turn every 10 ms for 3 s, then lighthouse 1 is hidden for the second half.
    let m: Vec<EvalMeasurement> = synth(&circle(0.0), 0.0, 0.01, 600)
        .into_iter()
        .filter(|m| m.measurement.time_s < 2.995 || m.measurement.lighthouse == 0)
        .collect();
    let e = evaluate(&mut tracker(), &m, &truth, &poses(), &EvalConfig::default()).unwrap();
    let r = &e.report;
    assert_eq!(r.measurements, 450);
    // First half: all but the first two (lighthouse 0's az and el before any of lighthouse 1).
    // Second half: lighthouse 0's measurements within 0.1 s of lighthouse 1's last (at 2.99 s):
    // 3.00, 3.01, 3.04, 3.05, 3.08 s and, at the boundary, 3.09 s.
    let two = r.fraction_two_lighthouses_fresh.unwrap() * 450.0;
    assert!(
        (two - 303.0).abs() < 1e-6 || (two - 304.0).abs() < 1e-6,
        "{two}"
    );
    assert!(r.adaptation.is_none());
}
