//! Tests of `lighthouse eval`: flag handling, the time bases, the report and the plot.
use super::*;

fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../data/testdata")
        .join(rel)
}

fn args() -> Args {
    Args {
        angles: Some(data("take5_block_angles.csv")),
        poses: Some(data("take5_lighthouses.json")),
        truth_angles: Some(data("take5_block_truth.csv")),
        optitrack: None,
        sim: None,
        seed: 1,
        duration: 60.0,
        mote: 0,
        swarm: false,
        motes: None,
        warmup: 0.0,
        schedule: None,
        threads: 1,
        offset: None,
        window: vec![],
        exclude: vec![],
        tracker: lighthouse_track::TrackerKind::Latest,
        tracker_config: None,
        tick_hz: SEED_TICK_HZ,
        truth_tick_hz: None,
        fit_offset: false,
        lag_profile: false,
        factory_calibration: FactoryCalibrationMode::Apply,
        max_gap: 0.1,
        outlier_deg: 10.0,
        json: true,
        plot: None,
        fixes_csv: None,
        paired_with: None,
        noise_window: vec![],
    }
}

#[test]
fn the_truth_can_be_re_timed_and_its_offset_fitted() {
    let plain = execute(&args()).unwrap();
    assert_eq!(plain.evaluation.report.truth_time_scale, 1.0);
    assert!(plain.note.is_none());
    let retimed = execute(&Args {
        truth_tick_hz: Some(10.8254e6),
        fit_offset: true,
        lag_profile: true,
        ..args()
    })
    .unwrap();
    let report = &retimed.evaluation.report;
    assert!((report.truth_time_scale - SEED_TICK_HZ / 10.8254e6).abs() < 1e-12);
    // The offset moved with the scale (mid-log truth time kept) and then by the fit.
    assert!((report.truth_offset_s - TAKE5_TIME_OFFSET_S).abs() > 1e-3);
    let note = retimed.note.unwrap();
    for part in ["re-timed", "offset fitted", "lag of the measured angles"] {
        assert!(note.contains(part), "{note}");
    }
    assert!(report.fixes > 0);
    for bad in [0.0, -1.0, f64::NAN] {
        let err = execute(&Args {
            truth_tick_hz: Some(bad),
            ..args()
        });
        assert!(err.is_err(), "{bad}");
    }
}

#[test]
fn excerpt_gives_json_with_the_required_fields_and_a_plot() {
    let outcome = execute(&args()).unwrap();
    let json = to_json(&outcome.evaluation, outcome.log.as_ref()).unwrap();
    let mae = json["mae_m"].as_array().unwrap();
    assert_eq!(mae.len(), 3);
    assert!(mae.iter().all(|v| v.as_f64().unwrap() >= 0.0));
    assert!(json["p99_3d_m"].as_f64().is_some());
    let fixes = json["fixes"].as_u64().unwrap();
    assert!(fixes > 150, "{json}");
    assert_eq!(json["log"]["rows"], 200);
    // 200 rows over ~6.6 s of hand-held motion: the paper's method is within centimetres.
    assert!(mae.iter().all(|v| v.as_f64().unwrap() < 0.10), "{json}");
    // Table text carries the same numbers.
    let table = outcome.evaluation.report.to_table();
    assert!(table.contains(&format!("fixes {fixes} scored")), "{table}");
    let path = std::env::temp_dir().join(format!("lh-eval-plot-{}.svg", std::process::id()));
    let mut a = args();
    a.plot = Some(path.clone());
    let outcome = execute(&a).unwrap();
    // The truth is sampled every 1/60 s over the fixes' span, and known on most of it.
    let track = &outcome.truth_track;
    let span = outcome.evaluation.fixes.last().unwrap().truth_time_s
        - outcome.evaluation.fixes.first().unwrap().truth_time_s;
    assert!(track.len() as f64 >= span * 60.0, "{} samples", track.len());
    assert!(
        track
            .windows(2)
            .all(|w| (w[1].0 - w[0].0 - TRUTH_STEP_S).abs() < 1e-9)
    );
    assert!(track.iter().filter(|(_, p)| p.is_some()).count() > track.len() / 2);
    plot(&outcome.evaluation, track, &path).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg"));
    assert!(svg.contains("Fig. 9"));
    assert!(svg.contains("Fig. 8 (X)"));
    assert!(svg.matches("<circle").count() > 0);
    assert!(svg.matches("<polyline").count() >= 6);
    std::fs::remove_file(&path).ok();
}

#[test]
fn segments_break_at_gaps_and_missing_values() {
    // A gap of 0.5 s between 0.2 and 0.7 with a 0.25 s limit: two runs.
    let points = [
        (0.0, Some(1.0)),
        (0.1, Some(2.0)),
        (0.2, Some(3.0)),
        (0.7, Some(4.0)),
        (0.8, Some(5.0)),
    ];
    let runs = segments(&points, 0.25);
    assert_eq!(
        runs,
        vec![
            vec![(0.0, 1.0), (0.1, 2.0), (0.2, 3.0)],
            vec![(0.7, 4.0), (0.8, 5.0)]
        ]
    );
    // No gap over the limit: one run.
    assert_eq!(segments(&points, 0.6).len(), 1);
    // Missing values break the run and are dropped; leading/trailing ones leave no empty run.
    let holes = [
        (0.0, None),
        (0.1, Some(1.0)),
        (0.2, None),
        (0.3, None),
        (0.4, Some(2.0)),
        (0.5, Some(3.0)),
        (0.6, None),
    ];
    assert_eq!(
        segments(&holes, 1.0),
        vec![vec![(0.1, 1.0)], vec![(0.4, 2.0), (0.5, 3.0)]]
    );
    assert!(segments(&[], 1.0).is_empty());
}

#[test]
fn bad_inputs_are_clear_errors() {
    // `--tracker` is parsed by clap through the kind's `FromStr`: its message is what a user sees.
    let err = "nope".parse::<lighthouse_track::TrackerKind>().unwrap_err();
    assert!(err.to_string().contains("unknown tracker"), "{err}");
    let mut a = args();
    a.exclude = vec![5.0, 1.0];
    assert!(execute(&a).err().unwrap().to_string().contains("--exclude"));
    let mut a = args();
    a.truth_angles = Some(data("take5_truth_excerpt.csv"));
    let err = execute(&a).err().unwrap().to_string();
    assert!(err.contains("another log"), "{err}");
    let mut a = args();
    a.poses = Some(data("missing.json"));
    assert!(
        execute(&a)
            .err()
            .unwrap()
            .to_string()
            .contains("missing.json")
    );
}

#[test]
fn simulated_factory_calibration_is_applied_by_default_and_can_be_ignored() {
    let scenario =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../docs/accuracy/sim_factory_cal.toml");
    let mut a = args();
    a.angles = None;
    a.poses = None;
    a.truth_angles = None;
    a.sim = Some(scenario);
    a.duration = 8.0;
    a.tracker = lighthouse_track::TrackerKind::Ekf;
    let applied = execute(&a).unwrap();
    let note = applied.note.unwrap();
    assert!(note.contains("factory calibration applied"), "{note}");
    // Both calibrations came over the radio (the motes' station-info records).
    assert!(note.contains("(A: ootx, B: ootx)"), "{note}");
    a.factory_calibration = FactoryCalibrationMode::Ignore;
    let ignored = execute(&a).unwrap();
    assert!(
        ignored
            .note
            .unwrap()
            .contains("factory calibration ignored")
    );
    let (good, bad) = (&applied.evaluation.report, &ignored.evaluation.report);
    let p50 = |r: &lighthouse_eval::EvalReport| r.p50_3d_m.unwrap();
    // ~1.5 deg of distortion moves the uncorrected fixes by centimetres; corrected, the
    // error is the receiver jitter's (millimetres, as on the ideal demo scenario).
    assert!(p50(good) < 0.005, "{}", good.to_table());
    assert!(
        p50(bad) > 5.0 * p50(good),
        "{} vs {}",
        bad.to_table(),
        good.to_table()
    );
}

#[test]
fn simulated_scenario_is_scored_against_its_truth() {
    let scenario =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/scenario-demo.toml");
    let mut a = args();
    a.angles = None;
    a.poses = None;
    a.truth_angles = None;
    a.sim = Some(scenario.clone());
    a.duration = 4.0;
    // Mote 2 (the line).
    a.mote = 2;
    let outcome = execute(&a).unwrap();
    let r = &outcome.evaluation.report;
    assert_eq!(r.truth, "sim");
    assert!(r.fixes > 300, "{}", r.to_table());
    // Exact poses, ~0.1 deg of jitter, fresh angles at 120 Hz: millimetres.
    assert!(r.mae_m.iter().all(|v| *v < 0.01), "{}", r.to_table());
    // The simulated receiver jitters by ~0.1 deg (and injects a few outliers).
    for s in &r.angle_streams {
        assert!(s.median_abs_deg.unwrap() < 0.1, "{s:?}");
    }
    let window = r.window_s.unwrap();
    assert!(window[1] - window[0] > 3.5 && window[1] < 4.5, "{window:?}");
    assert!(outcome.note.unwrap().contains("clock estimate"));
    // Every mote of the demo has its own address, so mote 0 is scored as well.
    a.mote = 0;
    let first = execute(&a).unwrap().evaluation.report;
    assert!(first.fixes > 300, "{}", first.to_table());
    // A mote the scenario does not have is a clear error, not a panic.
    a.mote = 99;
    let err = execute(&a).err().unwrap().to_string();
    assert!(err.contains("--mote 99"), "{err}");
}

#[test]
fn excluding_time_drops_fixes() {
    let all = execute(&args()).unwrap().evaluation.report;
    let mut a = args();
    let first = all.window_s.unwrap()[0];
    a.exclude = vec![first, first + 0.5];
    let fewer = execute(&a).unwrap().evaluation.report;
    assert!(fewer.fixes < all.fixes, "{} vs {}", fewer.fixes, all.fixes);
}

#[test]
fn the_swarm_scenario_runs_with_few_motes() {
    // the 1,000-mote scenario's setup (16 channels, slots) with 4 motes for 8 s
    let small = || Args {
        angles: None,
        poses: None,
        truth_angles: None,
        sim: Some(
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/scenario-swarm-1000.toml"),
        ),
        swarm: true,
        motes: Some(4),
        duration: 8.0,
        warmup: 6.5,
        ..args()
    };
    let r = swarm(&small()).unwrap();
    assert_eq!((r.motes, r.channels), (4, 16));
    assert_eq!(r.schedule, "slots");
    assert_eq!(r.motes_at_30hz_fraction, 1.0, "{r:?}");
    assert!(r.reports_delivered_fraction > 0.9, "{r:?}");
    let json = serde_json::to_value(&r).unwrap();
    for key in [
        "motes",
        "motes_at_30hz_fraction",
        "median_3d_error_m",
        "reports_delivered_fraction",
        "reports_per_channel_s",
    ] {
        assert!(json.get(key).is_some(), "{key}");
    }
    // bad input is an error, not a panic
    assert!(
        swarm(&Args {
            motes: Some(0),
            ..small()
        })
        .is_err()
    );
    assert!(
        swarm(&Args {
            schedule: Some("aloha".into()),
            ..small()
        })
        .is_err()
    );
    let csma = swarm(&Args {
        schedule: Some("csma".into()),
        ..small()
    })
    .unwrap();
    assert_eq!(csma.schedule, "csma");
}

#[test]
fn fixes_go_to_csv_and_a_second_tracker_is_compared_like_for_like() {
    let dir = std::env::temp_dir().join(format!("lighthouse-eval-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("fixes.csv");
    let outcome = execute(&Args {
        tracker: lighthouse_track::TrackerKind::Ekf,
        paired_with: Some(lighthouse_track::TrackerKind::FreshDlt),
        ..args()
    })
    .unwrap();
    write_fixes_csv(&outcome.evaluation, &csv).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 15);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), outcome.evaluation.fixes.len());
    let quality = header.iter().position(|h| *h == "quality").unwrap();
    let nees = header.iter().position(|h| *h == "nees").unwrap();
    for (row, fix) in rows.iter().zip(&outcome.evaluation.fixes) {
        assert_eq!(row.len(), 15);
        assert_eq!(row[quality], fix.fix.quality.name());
        // The ekf's fixes carry a covariance, so every row has its NEES.
        assert!(row[nees].parse::<f64>().unwrap() >= 0.0, "{row:?}");
        let e3: f64 = row[10].parse().unwrap();
        assert!((e3 - fix.error_3d_m).abs() < 1e-5);
    }
    let paired = outcome.paired.expect("--paired-with gives a comparison");
    assert_eq!(paired.this.tracker, "ekf");
    assert_eq!(paired.other.tracker, "fresh-dlt");
    assert!(paired.common > 0);
    assert_eq!(
        paired.common + paired.this_only,
        outcome.evaluation.fixes.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 14 on take 5, like for like: with the noise measured on 0-20 s (the reference file
/// `lighthouse noise` wrote) and 20-123 s scored, the default ekf beats fresh-dlt per axis and
/// at p99 over the measurements both fixed, and fixes more of them. Skips without shared/.
#[test]
fn take5_the_default_ekf_beats_fresh_dlt_on_the_measurements_both_fixed() {
    let shared = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/take5");
    if !shared.join("angles.csv").exists() {
        eprintln!(
            "SKIPPED: {} not found (shared/data absent)",
            shared.display()
        );
        return;
    }
    let outcome = execute(&Args {
        angles: Some(shared.join("angles.csv")),
        poses: Some(
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../../tests/reference/take5_lighthouses_noise.json"),
        ),
        truth_angles: Some(shared.join("truth_angles.csv")),
        exclude: vec![0.0, 20.0],
        tracker: lighthouse_track::TrackerKind::Ekf,
        paired_with: Some(lighthouse_track::TrackerKind::FreshDlt),
        ..args()
    })
    .unwrap();
    let p = outcome.paired.unwrap();
    eprintln!("{}", p.to_table());
    assert!(p.common > 2000, "{p:?}");
    for k in 0..3 {
        assert!(p.this.mae_m[k] < p.other.mae_m[k], "axis {k}: {p:?}");
    }
    assert!(
        p.this.p99_3d_m.unwrap() < p.other.p99_3d_m.unwrap(),
        "{p:?}"
    );
    assert!(p.this.fixes > p.other.fixes, "{p:?}");
    // The bound on any `good` class: two lighthouses fresh at 80-90% of the measurements.
    let two = outcome
        .evaluation
        .report
        .fraction_two_lighthouses_fresh
        .unwrap();
    assert!((0.8..0.9).contains(&two), "{two}");
}

/// `--noise-window` on a simulated receiver: the noise is measured on the window's angles (the
/// drone's 0.03 deg hits plus the timing jitter, well under the 0.5 deg prior), the tracker
/// starts from it, and the window is not scored.
#[test]
fn a_simulated_receivers_noise_is_measured_on_a_window_and_that_window_is_not_scored() {
    let scenario =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/scenario-drone.toml");
    let sim_args = |noise_window: Vec<f64>| Args {
        angles: None,
        poses: None,
        truth_angles: None,
        sim: Some(scenario.clone()),
        duration: 15.0,
        tracker: lighthouse_track::TrackerKind::Ekf,
        noise_window,
        ..args()
    };
    let outcome = execute(&sim_args(vec![0.0, 5.0])).unwrap();
    let report = &outcome.evaluation.report;
    assert!(
        outcome
            .evaluation
            .fixes
            .iter()
            .all(|f| f.truth_time_s > 5.0),
        "a fix in the noise window was scored"
    );
    assert_eq!(report.exclude_s, vec![[0.0, 5.0]]);
    // The floor of the adaptation is the measured noise: every stream ends at or above it and
    // far below the prior.
    let adapted = report.adaptation.as_ref().unwrap();
    for streams in &adapted.angle_std_deg {
        for &std in streams {
            assert!((0.02..0.15).contains(&std), "{adapted:?}");
        }
    }
    // A window without angles of a station is a clear error.
    let err = execute(&sim_args(vec![100.0, 101.0])).err().unwrap();
    assert!(format!("{err:#}").contains("too few angles"), "{err:#}");
}
