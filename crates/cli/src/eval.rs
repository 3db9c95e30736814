//! `lighthouse eval`: runs a tracker over a recorded angle log in time order, compares every fix
//! with the ground truth at the fix's time, and prints the paper's table (or JSON), optionally
//! drawing the paper's Fig. 8 (trajectory against truth per axis) and Fig. 9 (error over time).
//!
//! Truth is take 5's truth angles (`--truth-angles`, each truth stream interpolated at the fix's
//! time and triangulated) or an OptiTrack Motive export (`--optitrack` with `--offset`). Time:
//! the tracker sees `mote_ticks / tick_hz`; truth time = that minus the offset; `--window` and
//! `--exclude` are in truth time.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use lighthouse_data::angles::SEED_TICK_HZ;
use lighthouse_data::truth::{TAKE5_TIME_OFFSET_S, TAKE5_TRUTH_WINDOW_S};
use lighthouse_data::{AngleLogSummary, RowStatus};
use lighthouse_eval::{
    EvalConfig, Evaluation, MotiveTruth, TruthAngleSource, TruthSource, evaluate,
    measurements_from_log, to_geometry_poses,
};

/// Arguments of `lighthouse eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Angle log (5-column CSV: azA_deg, elA_deg, azB_deg, elB_deg, mote_ticks).
    #[arg(long, required_unless_present = "sim", conflicts_with = "sim")]
    pub angles: Option<PathBuf>,
    /// Lighthouse poses (JSON, format of shared/data/take5/lighthouses.json).
    #[arg(long, required_unless_present = "sim", conflicts_with = "sim")]
    pub poses: Option<PathBuf>,
    /// Truth angles per measurement (take 5's truth_angles.csv).
    #[arg(
        long,
        conflicts_with_all = ["optitrack", "sim"],
        required_unless_present_any = ["optitrack", "sim"]
    )]
    pub truth_angles: Option<PathBuf>,
    /// OptiTrack Motive CSV export (format 1.2x) with the receiver's rigid body.
    #[arg(long, requires = "offset", conflicts_with = "sim")]
    pub optitrack: Option<PathBuf>,
    /// Simulated scenario (TOML): run it, decode its gateway bytes, and score one mote against
    /// the simulated truth (instead of --angles/--poses/truth files). Times are then seconds of
    /// simulated time.
    #[arg(long, value_name = "SCENARIO.toml")]
    pub sim: Option<PathBuf>,
    /// With --sim: the simulator's seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// With --sim: simulated seconds to run.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// With --sim: index of the mote to score (scenario order).
    #[arg(long, default_value_t = 0)]
    pub mote: usize,
    /// With --sim: track every mote of the scenario (one tracker each, all gateways decoded)
    /// and print the swarm's figures (fixes per mote, 3D error of all fixes, reports delivered,
    /// per channel-second) instead of one mote's table.
    #[arg(long, requires = "sim")]
    pub swarm: bool,
    /// With --swarm: replace the scenario's motes by N hand-held motes in front of its
    /// stations (as `lighthouse sim --motes`).
    #[arg(long, requires = "swarm", value_name = "N")]
    pub motes: Option<usize>,
    /// With --swarm: seconds at the start left out of the scores (the slotted schedule locks
    /// on within the first OOTX frame, 3 s).
    #[arg(long, requires = "swarm", default_value_t = 0.0)]
    pub warmup: f64,
    /// With --swarm: override the scenario's `[radio] schedule` (`csma` or `slots`), to compare
    /// both on one scenario.
    #[arg(long, requires = "swarm", value_name = "csma|slots")]
    pub schedule: Option<String>,
    /// With --swarm: simulator worker threads.
    #[arg(long, requires = "swarm", default_value_t = 1)]
    pub threads: usize,
    /// Truth time = mote_ticks / tick_hz - offset, seconds (take 3's OptiTrack: 52.409).
    /// Default with --truth-angles: 32.0492 (take 5).
    #[arg(long, allow_negative_numbers = true)]
    pub offset: Option<f64>,
    /// Score only fixes whose truth time is in [T0, T1] (default with --truth-angles: take 5's
    /// valid truth, 0 123; with --optitrack: the whole take).
    #[arg(long, num_args = 2, value_names = ["T0", "T1"], allow_negative_numbers = true)]
    pub window: Vec<f64>,
    /// Leave truth time [T0, T1] out of the scores (repeatable).
    #[arg(long, num_args = 2, value_names = ["T0", "T1"], allow_negative_numbers = true,
          action = clap::ArgAction::Append)]
    pub exclude: Vec<f64>,
    /// Tracker: latest (the paper's), fresh-dlt, ekf or ekf-smooth.
    #[arg(long, default_value = "latest")]
    pub tracker: lighthouse_track::TrackerKind,
    /// Also run this tracker (same config) and compare the two over the measurements both gave
    /// a fix for (JSON: `paired`): like for like when they publish for different shares.
    #[arg(long, value_name = "TRACKER", conflicts_with = "swarm")]
    pub paired_with: Option<lighthouse_track::TrackerKind>,
    /// Tracker configuration (TOML of lighthouse_track::TrackerConfig); default: its defaults.
    #[arg(long)]
    pub tracker_config: Option<PathBuf>,
    /// Tick rate of the mote's timer, Hz.
    #[arg(long, default_value_t = SEED_TICK_HZ)]
    pub tick_hz: f64,
    /// Re-time the truth to a mote clock of this many Hz (truth time = mote_ticks / HZ -
    /// offset) instead of --tick-hz, the recording's convention. Take 5's mote runs at
    /// ~10.8254 MHz by the lighthouse cadence (lighthouse-track's clock estimate). The offset
    /// then starts at the value that keeps truth time unchanged mid-log (see --fit-offset).
    #[arg(long, value_name = "HZ", conflicts_with = "sim")]
    pub truth_tick_hz: Option<f64>,
    /// Fit the truth offset (within +-0.25 s of the starting one) to the measured angles: the
    /// offset minimising the mean over streams of the median absolute angle error. A time
    /// synchronisation of the ruler, printed with the result.
    #[arg(long, conflicts_with = "sim")]
    pub fit_offset: bool,
    /// Print how far the measured angles lag the truth, per 10 s of truth time (a truth time
    /// base at the wrong clock rate shows as a lag that drifts linearly).
    #[arg(long, conflicts_with = "sim")]
    pub lag_profile: bool,
    /// Longest OptiTrack gap to interpolate the truth across, seconds.
    #[arg(long, default_value_t = MotiveTruth::DEFAULT_MAX_GAP_S)]
    pub max_gap: f64,
    /// Angle errors above this many degrees count as outliers.
    #[arg(long, default_value_t = 10.0)]
    pub outlier_deg: f64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Draw Fig. 8 (trajectory against truth per axis) and Fig. 9 (error over time) as SVG.
    #[arg(long, value_name = "OUT.svg")]
    pub plot: Option<PathBuf>,
    /// Write every scored fix as CSV (truth time, fix, truth, error, quality class, claimed
    /// 1-sigma, NEES, lighthouses used), for analyses the table does not make.
    #[arg(long, value_name = "OUT.csv")]
    pub fixes_csv: Option<PathBuf>,
    /// With --sim: measure each station's angle noise on the simulated angles whose truth time
    /// is in [T0, T1] (their residuals against the true angles, as `lighthouse calibrate` and
    /// `lighthouse noise` do on a calibration window), start the tracker from it as from a
    /// poses file's `angle_noise`, and leave the window out of the scores.
    #[arg(long, num_args = 2, value_names = ["T0", "T1"], requires = "sim")]
    pub noise_window: Vec<f64>,
    /// With --sim: apply the base stations' factory calibrations (decoded from the motes'
    /// station-info records, else the scenario's) in the tracker, or ignore them.
    #[arg(long, value_enum, default_value_t = FactoryCalibrationMode::Apply)]
    pub factory_calibration: FactoryCalibrationMode,
}

/// `--factory-calibration`: whether the tracker corrects for the stations' factory calibration.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FactoryCalibrationMode {
    /// Correct every lighthouse whose calibration is known (`Tracker::set_factory_calibration`).
    Apply,
    /// Track on the raw angles.
    Ignore,
}

/// What one evaluation produced.
pub struct Outcome {
    /// Row counts of the angle log (recordings only).
    pub log: Option<AngleLogSummary>,
    /// The evaluation.
    pub evaluation: Evaluation,
    /// A line describing the input (simulations: decoded reports, clock estimate).
    pub note: Option<String>,
    /// The truth sampled on a regular grid over the scored fixes' span (`None` where the source
    /// has no truth), for the plot; empty unless `--plot` was given.
    pub truth_track: Vec<TruthSample>,
    /// More members of the JSON object (simulations: `security`).
    pub extra: Vec<(&'static str, serde_json::Value)>,
    /// The comparison of `--paired-with`.
    pub paired: Option<lighthouse_eval::paired::PairedReport>,
}

/// One sample of the plot's truth grid: truth time (s), the true position (m) or `None` where
/// the source has no truth.
pub type TruthSample = (f64, Option<[f64; 3]>);

/// Step of the plot's truth grid, seconds.
const TRUTH_STEP_S: f64 = 1.0 / 60.0;
/// The plot breaks a fix line where consecutive fixes are more than this apart, seconds.
const PLOT_MAX_GAP_S: f64 = 0.25;

/// `truth` sampled every `TRUTH_STEP_S` over the span of the scored fixes (clipped to the
/// scored window), `None` where the source has no truth or interpolates it over more than
/// `PLOT_MAX_GAP_S`.
fn sample_truth(evaluation: &Evaluation, truth: &dyn TruthSource) -> Vec<TruthSample> {
    let (Some(first), Some(last)) = (evaluation.fixes.first(), evaluation.fixes.last()) else {
        return Vec::new();
    };
    let (mut t0, mut t1) = (first.truth_time_s, last.truth_time_s);
    if let Some([w0, w1]) = evaluation.report.window_s {
        t0 = t0.max(w0);
        t1 = t1.min(w1);
    }
    if !(t0.is_finite() && t1.is_finite() && t0 <= t1) {
        return Vec::new();
    }
    let steps = ((t1 - t0) / TRUTH_STEP_S).floor() as usize;
    (0..=steps)
        .map(|i| {
            let t = t0 + i as f64 * TRUTH_STEP_S;
            // Truth interpolated over a long gap (take 5's truth angles exist only where the
            // mote measured) is a straight line, not a trajectory: leave it out of the plot.
            let stretched = truth
                .interpolation_span_s(t)
                .is_some_and(|span| span > PLOT_MAX_GAP_S);
            let position = (!stretched)
                .then(|| truth.position_at(t))
                .flatten()
                .map(|p| [p.x, p.y, p.z]);
            (t, position)
        })
        .collect()
}

/// Splits a time-ordered series into the runs to draw as separate lines: a run ends at a point
/// with no value (`None`) and where the next point is more than `max_gap_s` later.
fn segments(points: &[(f64, Option<f64>)], max_gap_s: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    for &(t, value) in points {
        let gap = current
            .last()
            .is_some_and(|&(last, _)| t - last > max_gap_s);
        if (value.is_none() || gap) && !current.is_empty() {
            out.push(std::mem::take(&mut current));
        }
        if let Some(v) = value {
            current.push((t, v));
        }
    }
    if !current.is_empty() {
        out.push(current);
    }
    out
}

fn pairs(values: &[f64], flag: &str) -> anyhow::Result<Vec<(f64, f64)>> {
    if !values.len().is_multiple_of(2) {
        bail!("{flag} takes two numbers, T0 and T1");
    }
    values
        .chunks(2)
        .map(|c| {
            if c[0].is_finite() && c[1].is_finite() && c[0] <= c[1] {
                Ok((c[0], c[1]))
            } else {
                bail!("{flag} {} {}: need finite T0 <= T1", c[0], c[1])
            }
        })
        .collect()
}

/// `eval --sim --swarm`: every mote of the scenario tracked ([`lighthouse_eval::swarm`]).
pub fn swarm(args: &Args) -> anyhow::Result<lighthouse_eval::swarm::SwarmReport> {
    let Some(path) = &args.sim else {
        bail!("--swarm needs --sim SCENARIO.toml");
    };
    if !(args.duration.is_finite() && args.duration > 0.0) {
        bail!("--duration must be positive, got {}", args.duration);
    }
    let mut scenario = lighthouse_sim::Scenario::load(path)
        .with_context(|| format!("loading scenario {}", path.display()))?;
    if let Some(n) = args.motes {
        if n == 0 {
            bail!("--motes must be at least 1");
        }
        scenario.motes = lighthouse_sim::Scenario::swarm(n).motes;
        scenario
            .validate()
            .with_context(|| format!("{} with --motes {n}", path.display()))?;
    }
    if let Some(name) = &args.schedule {
        scenario.radio.schedule = match name.as_str() {
            "csma" => lighthouse_sim::TxScheduleKind::Csma,
            "slots" => lighthouse_sim::TxScheduleKind::Slots,
            other => bail!("--schedule {other:?}: give csma or slots"),
        };
        scenario
            .validate()
            .with_context(|| format!("{} with --schedule {name}", path.display()))?;
    }
    let tracker_config = match &args.tracker_config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str::<lighthouse_track::TrackerConfig>(&text)
                .with_context(|| format!("{}", p.display()))?
        }
        None => lighthouse_track::TrackerConfig::default(),
    };
    let kind = args.tracker;
    let make = move |poses: &[lighthouse_geometry::LighthousePose]| {
        kind.build(poses.to_vec(), &tracker_config)
            .map_err(|e| lighthouse_eval::EvalError::Inconsistent(e.to_string()))
    };
    let run = lighthouse_eval::swarm::SwarmRun {
        seed: args.seed,
        duration_s: args.duration,
        warmup_s: args.warmup,
        threads: args.threads,
    };
    Ok(lighthouse_eval::swarm::run(scenario, &run, &make)?)
}

/// Loads the inputs and runs the evaluation.
pub fn execute(args: &Args) -> anyhow::Result<Outcome> {
    if !(args.tick_hz.is_finite() && args.tick_hz > 0.0) {
        bail!("--tick-hz must be positive, got {}", args.tick_hz);
    }
    if let Some(scenario) = &args.sim {
        return sim_source::execute(scenario, args);
    }
    let (Some(angles_path), Some(poses_path)) = (&args.angles, &args.poses) else {
        bail!("give --angles FILE and --poses FILE (or --sim SCENARIO)");
    };
    let poses_file = lighthouse_data::read_poses_file(poses_path)?;
    let file_noise = (poses_file.angle_noise_deg(), poses_file.angle_jitter_deg());
    let named = poses_file.lighthouses;
    let poses = to_geometry_poses(&named)?;
    let rows = lighthouse_data::read_angle_log(angles_path)?;
    let log = AngleLogSummary::of(&rows);
    let measurements = measurements_from_log(&rows, args.tick_hz);
    if measurements.is_empty() {
        bail!("{}: no valid measurement ({log})", angles_path.display());
    }

    let mut window = pairs(&args.window, "--window")?.first().copied();
    let truth: Box<dyn TruthSource> = match (&args.truth_angles, &args.optitrack) {
        (Some(path), None) => {
            let truth = lighthouse_data::read_truth_angles(path)?;
            lighthouse_eval::check_truth_matches_log(&truth, &rows)?;
            window = window.or(Some(TAKE5_TRUTH_WINDOW_S));
            Box::new(
                TruthAngleSource::new(&truth, &poses, None)
                    .with_context(|| format!("truth angles {}", path.display()))?,
            )
        }
        (None, Some(path)) => {
            let take = lighthouse_data::read_motive_csv(path)?;
            if take.frames.is_empty() {
                bail!("{}: no tracked frame", path.display());
            }
            Box::new(MotiveTruth::new(take, args.max_gap))
        }
        _ => bail!("give exactly one of --truth-angles FILE and --optitrack FILE --offset SECONDS"),
    };
    let truth_offset_s = match (args.offset, &args.truth_angles) {
        (Some(o), _) => o,
        (None, Some(_)) => TAKE5_TIME_OFFSET_S,
        (None, None) => bail!("--optitrack needs --offset SECONDS"),
    };

    let (time_base, note) = truth_time_base(
        args,
        &measurements,
        truth.as_ref(),
        &poses,
        truth_offset_s,
        window,
    )?;
    // Recordings carry no station info: the trackers run uncalibrated.
    let run = |kind| {
        run_tracker(
            args,
            kind,
            &measurements,
            truth.as_ref(),
            &poses,
            &time_base,
            window,
            &[],
            &file_noise,
        )
    };
    let evaluation = run(args.tracker)?;
    let paired = match args.paired_with {
        Some(kind) => Some(lighthouse_eval::paired::paired(&evaluation, &run(kind)?)),
        None => None,
    };
    let truth_track = if args.plot.is_some() {
        sample_truth(&evaluation, truth.as_ref())
    } else {
        Vec::new()
    };
    Ok(Outcome {
        log: Some(log),
        evaluation,
        note,
        truth_track,
        extra: Vec::new(),
        paired,
    })
}

/// The truth time base of `--truth-tick-hz` / `--fit-offset` (an [`EvalConfig`] holding only
/// the offset and scale), and the lines describing it (offset fit, lag profile) if any.
fn truth_time_base(
    args: &Args,
    measurements: &[lighthouse_eval::EvalMeasurement],
    truth: &dyn TruthSource,
    poses: &[lighthouse_geometry::LighthousePose],
    truth_offset_s: f64,
    window: Option<(f64, f64)>,
) -> anyhow::Result<(EvalConfig, Option<String>)> {
    use lighthouse_eval::timing;
    use std::fmt::Write as _;

    let mut base = EvalConfig {
        truth_offset_s,
        ..EvalConfig::default()
    };
    let mut lines = String::new();
    if let Some(hz) = args.truth_tick_hz {
        if !(hz.is_finite() && hz > 0.0) {
            bail!("--truth-tick-hz must be positive, got {hz}");
        }
        let scale = args.tick_hz / hz;
        let mid = measurements[measurements.len() / 2].measurement.time_s;
        base.truth_offset_s = timing::offset_for_scale(&base, scale, mid);
        base.truth_time_scale = scale;
        writeln!(
            lines,
            "truth re-timed to a {hz:.1} Hz mote clock: scale {scale:.8}, offset {:.4} s",
            base.truth_offset_s
        )?;
    }
    let window = window.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    if args.fit_offset {
        let fit = timing::fit_truth_offset(measurements, truth, poses, &base, window, 0.25)?;
        writeln!(
            lines,
            "truth offset fitted: {:.5} s (was {:.5} s), mean median |angle error| {:.4} deg \
             (was {:.4}), {} measurements",
            fit.offset_s,
            base.truth_offset_s,
            fit.objective_deg,
            fit.start_objective_deg,
            fit.measurements
        )?;
        base.truth_offset_s = fit.offset_s;
    }
    if args.lag_profile {
        let profile = timing::lag_profile(measurements, truth, poses, &base, window, 10.0);
        writeln!(
            lines,
            "lag of the measured angles behind the truth, per 10 s:"
        )?;
        for (t, lag, n) in &profile {
            writeln!(
                lines,
                "  t {t:6.1} s: {:+6.1} ms ({n} measurements)",
                lag * 1e3
            )?;
        }
        if let Some((slope, _)) = timing::lag_trend(&profile) {
            writeln!(lines, "  trend: {:+.2} ms per 10 s", slope * 1e4)?;
        }
    }
    let note = (!lines.is_empty()).then(|| lines.trim_end().to_string());
    Ok((base, note))
}

/// Builds the tracker of `--tracker` (with `--tracker-config`) and evaluates it.
#[allow(clippy::too_many_arguments)]
fn run_tracker(
    args: &Args,
    kind: lighthouse_track::TrackerKind,
    measurements: &[lighthouse_eval::EvalMeasurement],
    truth: &dyn TruthSource,
    poses: &[lighthouse_geometry::LighthousePose],
    time_base: &EvalConfig,
    window: Option<(f64, f64)>,
    calibrations: &[Option<lighthouse_geometry::FactoryCalibration>],
    file_noise: &FileNoise,
) -> anyhow::Result<Evaluation> {
    let mut tracker_config = match &args.tracker_config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            toml::from_str::<lighthouse_track::TrackerConfig>(&text)
                .with_context(|| format!("{}", path.display()))?
        }
        None => lighthouse_track::TrackerConfig::default(),
    };
    let source = tracker_config.apply_file_noise(&file_noise.0);
    tracker_config.apply_file_jitter(&file_noise.1);
    eprintln!(
        "starting angle noise ({}): {}",
        match source {
            lighthouse_track::NoiseSource::Config => "from --tracker-config",
            lighthouse_track::NoiseSource::PosesFile => "from the poses file's angle_noise",
            lighthouse_track::NoiseSource::PosesFileAndPrior =>
                "from the poses file where it has one, else the prior",
            lighthouse_track::NoiseSource::Prior => "the prior, no angle_noise in the poses file",
        },
        tracker_config
            .angle_std_deg()
            .iter()
            .take(poses.len())
            .map(|[az, el]| format!("[{az:.3}, {el:.3}] deg"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    let mut tracker = kind.build(poses.to_vec(), &tracker_config)?;
    for (lighthouse, calibration) in calibrations.iter().enumerate() {
        tracker.set_factory_calibration(lighthouse, *calibration);
    }
    let config = EvalConfig {
        truth_offset_s: time_base.truth_offset_s,
        truth_time_scale: time_base.truth_time_scale,
        window_s: window,
        exclude_s: {
            let mut exclude = pairs(&args.exclude, "--exclude")?;
            exclude.extend(pairs(&args.noise_window, "--noise-window")?);
            exclude
        },
        outlier_deg: args.outlier_deg,
        ..EvalConfig::default()
    };
    Ok(evaluate(
        tracker.as_mut(),
        measurements,
        truth,
        poses,
        &config,
    )?)
}

/// Each station's angle noise (`residual_std_deg`) from the simulated angles whose truth time
/// is in `window`: measured minus the true position projected through the station's pose, in
/// time order, summarised as `lighthouse calibrate` summarises its residuals.
fn sim_angle_noise(
    source: &lighthouse_eval::sim::SimSource,
    time_base: &EvalConfig,
    window: (f64, f64),
    calibrations: &[Option<lighthouse_geometry::FactoryCalibration>],
) -> anyhow::Result<FileNoise> {
    use lighthouse_eval::TruthSource as _;
    use lighthouse_track::model::{predict_angle, predict_distorted_angle};
    let (t0, t1) = (window.0.min(window.1), window.0.max(window.1));
    let mut residuals: Vec<[Vec<f64>; 2]> = vec![[Vec::new(), Vec::new()]; source.poses.len()];
    for m in &source.measurements {
        let t = time_base.to_truth_time(m.measurement.time_s);
        if !(t0..=t1).contains(&t) {
            continue;
        }
        let (Some(pose), Some(position)) = (
            source.poses.get(m.measurement.lighthouse),
            source.truth.position_at(t),
        ) else {
            continue;
        };
        // The angle the tracker's own model predicts at the truth (with the factory calibration
        // it applies), so the residual is what the tracker will see as noise.
        let lighthouse = m.measurement.lighthouse;
        let prediction = match calibrations.get(lighthouse).copied().flatten() {
            Some(cal) => predict_distorted_angle(pose, &position, m.measurement.axis, &cal),
            None => predict_angle(pose, &position, m.measurement.axis),
        };
        let Some(prediction) = prediction else {
            continue;
        };
        let axis = m.measurement.axis.index();
        let e = (m.measurement.angle_rad - prediction.angle_rad).to_degrees();
        if e.is_finite() {
            residuals[lighthouse][axis].push(e);
        }
    }
    let mut noise = FileNoise::default();
    for (i, per_axis) in residuals.iter().enumerate() {
        let n = crate::calibrate::noise_from_residuals(per_axis).with_context(|| {
            format!(
                "--noise-window [{t0}, {t1}] s: too few angles of station {i} ({} / {})",
                per_axis[0].len(),
                per_axis[1].len()
            )
        })?;
        noise.0.push(Some(n.residual_std_deg));
        noise.1.push(Some(n.jitter_std_deg));
    }
    Ok(noise)
}

/// A poses file's (or a calibration window's) angle noise per station: the residuals'
/// robust std and their sample-to-sample part, `[az, el]` degrees each.
type FileNoise = (Vec<Option<[f64; 2]>>, Vec<Option<[f64; 2]>>);

/// The log's row counts as JSON.
fn log_json(log: &AngleLogSummary) -> serde_json::Value {
    serde_json::json!({
        "rows": log.rows,
        "valid": log.count(RowStatus::Valid),
        "failed_packets": log.count(RowStatus::FailedPacket),
        "bad_ticks": log.count(RowStatus::BadTicks),
        "not_one_angle": log.count(RowStatus::NotOneAngle),
        "angle_out_of_range": log.count(RowStatus::AngleOutOfRange),
    })
}

/// The report as one JSON object: the report's fields, plus `log` (the row counts) if given.
pub fn to_json(
    evaluation: &Evaluation,
    log: Option<&AngleLogSummary>,
) -> anyhow::Result<serde_json::Value> {
    let mut value = serde_json::to_value(&evaluation.report)?;
    if let (Some(map), Some(log)) = (value.as_object_mut(), log) {
        map.insert("log".into(), log_json(log));
    }
    Ok(value)
}

/// Runs `lighthouse eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.swarm {
        let report = swarm(&args)?;
        if args.json {
            println!("{}", serde_json::to_string(&report)?);
        } else {
            println!("{}", serde_json::to_string_pretty(&report)?);
        }
        return Ok(());
    }
    let outcome = execute(&args)?;
    if !args.json {
        if let (Some(path), Some(log)) = (&args.angles, &outcome.log) {
            println!("angle log {}: {log}", path.display());
        }
        if let Some(note) = &outcome.note {
            println!("{note}");
        }
    }
    if let Some(path) = &args.fixes_csv {
        write_fixes_csv(&outcome.evaluation, path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let mut extra = outcome.extra.clone();
    if let Some(paired) = &outcome.paired {
        extra.push(("paired", serde_json::to_value(paired)?));
    }
    present_with(
        &outcome.evaluation,
        outcome.log.as_ref(),
        args.json,
        args.plot
            .as_deref()
            .map(|p| (p, outcome.truth_track.as_slice())),
        &extra,
    )?;
    if let (Some(paired), false) = (&outcome.paired, args.json) {
        print!("{}", paired.to_table());
    }
    Ok(())
}

/// Writes `evaluation`'s scored fixes to `path` as CSV (`--fixes-csv`): one row per fix, the
/// covariance-derived columns empty for fixes without one.
pub fn write_fixes_csv(evaluation: &Evaluation, path: &Path) -> anyhow::Result<()> {
    use std::fmt::Write as _;
    let mut out = String::from(
        "truth_time_s,x_m,y_m,z_m,truth_x_m,truth_y_m,truth_z_m,error_x_m,error_y_m,error_z_m,\
         error_3d_m,quality,std_m,nees,lighthouses\n",
    );
    for r in &evaluation.fixes {
        let f = &r.fix;
        let (std, nees) = match &f.covariance_m2 {
            Some(c) => (
                format!("{:.6}", (c[0][0] + c[1][1] + c[2][2]).sqrt()),
                lighthouse_eval::stats::nees(&r.error_m, c)
                    .map_or(String::new(), |n| format!("{n:.4}")),
            ),
            None => (String::new(), String::new()),
        };
        let lighthouses: Vec<String> = f.lighthouses.iter().map(|i| i.to_string()).collect();
        writeln!(
            out,
            "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{},{std},{nees},{}",
            r.truth_time_s,
            f.position_m[0],
            f.position_m[1],
            f.position_m[2],
            r.truth_m[0],
            r.truth_m[1],
            r.truth_m[2],
            r.error_m[0],
            r.error_m[1],
            r.error_m[2],
            r.error_3d_m,
            f.quality,
            lighthouses.join(" ")
        )?;
    }
    std::fs::write(path, out)?;
    Ok(())
}

/// Prints an evaluation the way `lighthouse eval` does: the table, or one JSON object (with
/// `log`, the angle log's row counts, when given); and draws the plot when asked (to the path,
/// with the truth sampled as [`Outcome::truth_track`]). Any source of
/// measurements and truth (e.g. a simulated scenario run through
/// [`lighthouse_eval::evaluate`] with a [`lighthouse_eval::TruthFn`]) can use it.
pub fn present(
    evaluation: &Evaluation,
    log: Option<&AngleLogSummary>,
    json: bool,
    plot_to: Option<(&Path, &[TruthSample])>,
) -> anyhow::Result<()> {
    present_with(evaluation, log, json, plot_to, &[])
}

/// [`present`] with `extra` members in the JSON object.
fn present_with(
    evaluation: &Evaluation,
    log: Option<&AngleLogSummary>,
    json: bool,
    plot_to: Option<(&Path, &[TruthSample])>,
    extra: &[(&'static str, serde_json::Value)],
) -> anyhow::Result<()> {
    if let Some((path, truth_track)) = plot_to {
        plot(evaluation, truth_track, path)
            .with_context(|| format!("plotting {}", path.display()))?;
    }
    if json {
        let mut value = to_json(evaluation, log)?;
        if let Some(map) = value.as_object_mut() {
            for (k, v) in extra {
                map.insert((*k).into(), v.clone());
            }
        }
        println!("{}", serde_json::to_string(&value)?);
    } else {
        print!("{}", evaluation.report.to_table());
        if let Some((path, _)) = plot_to {
            println!("plot written to {}", path.display());
        }
    }
    Ok(())
}

/// Draws Fig. 8 (X, Y, Z of the fixes against the truth over time) and Fig. 9 (the error of
/// each axis over time) into one SVG, four panels stacked. The truth line is `truth_track`
/// (time, position or `None` where unknown; see [`Outcome::truth_track`]), broken where the
/// truth is missing; the error lines break where consecutive fixes are more than
/// `PLOT_MAX_GAP_S` apart.
pub fn plot(
    evaluation: &Evaluation,
    truth_track: &[TruthSample],
    path: &Path,
) -> anyhow::Result<()> {
    use plotters::prelude::*;

    let fixes = &evaluation.fixes;
    if fixes.is_empty() {
        bail!("no scored fix to plot");
    }
    let t0 = fixes.first().map_or(0.0, |f| f.truth_time_s);
    let t1 = fixes.last().map_or(1.0, |f| f.truth_time_s).max(t0 + 1e-3);
    let root = SVGBackend::new(path, (1200, 1400)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let title = format!(
        "{} vs {}: {} fixes",
        evaluation.report.tracker, evaluation.report.truth, evaluation.report.fixes
    );
    let root = root
        .titled(&title, ("sans-serif", 24))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let panels = root.split_evenly((4, 1));
    let axis_names = ["X (m)", "Y (m)", "Z (m)"];
    for (k, area) in panels.iter().take(3).enumerate() {
        // The range covers the truth and the bulk of the fixes (1st..99th percentile), so a
        // few wild stale fixes do not squash the trajectory.
        let mut values: Vec<f64> = fixes.iter().map(|f| f.truth_m[k]).collect();
        let truth_k: Vec<(f64, Option<f64>)> = truth_track
            .iter()
            .filter(|(t, _)| *t >= t0 && *t <= t1)
            .map(|(t, p)| (*t, p.map(|p| p[k])))
            .collect();
        values.extend(truth_k.iter().filter_map(|(_, v)| *v));
        let mut fixed: Vec<f64> = fixes.iter().map(|f| f.fix.position_m[k]).collect();
        fixed.sort_by(f64::total_cmp);
        let lo_fix = fixed[fixed.len() / 100];
        let hi_fix = fixed[fixed.len() - 1 - fixed.len() / 100];
        values.push(lo_fix);
        values.push(hi_fix);
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let pad = ((hi - lo) * 0.05).max(1e-3);
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(70)
            .caption(
                format!(
                    "Fig. 8 ({}): fix (blue) vs truth (black)",
                    &axis_names[k][..1]
                ),
                ("sans-serif", 18),
            )
            .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("truth time (s)")
            .y_desc(axis_names[k])
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let (ylo, yhi) = (lo - pad, hi + pad);
        chart
            .draw_series(
                fixes
                    .iter()
                    .filter(|f| f.fix.position_m[k] >= ylo && f.fix.position_m[k] <= yhi)
                    .map(|f| Circle::new((f.truth_time_s, f.fix.position_m[k]), 1, BLUE.filled())),
            )
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        // The grid is regular, so only missing truth breaks the line.
        for run in segments(&truth_k, 2.0 * TRUTH_STEP_S) {
            chart
                .draw_series(LineSeries::new(run, BLACK.stroke_width(1)))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    // Fig. 9: the error of each axis over time, in cm, clipped at the 99.5th percentile of
    // |error| so the periods of small error stay readable.
    let mut errors: Vec<f64> = fixes
        .iter()
        .flat_map(|f| f.error_m.map(|e| (e * 100.0).abs()))
        .collect();
    errors.sort_by(f64::total_cmp);
    let top = errors[errors.len() - 1 - errors.len() / 200].max(1.0) * 1.1;
    let mut chart = ChartBuilder::on(&panels[3])
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(70)
        .caption(
            "Fig. 9: error over time, X red, Y green, Z blue (clipped at the 99.5th percentile)",
            ("sans-serif", 18),
        )
        .build_cartesian_2d(t0..t1, -top..top)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("truth time (s)")
        .y_desc("fix - truth (cm)")
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    for (k, colour) in [RED, GREEN, BLUE].into_iter().enumerate() {
        let points: Vec<(f64, Option<f64>)> = fixes
            .iter()
            .map(|f| {
                (
                    f.truth_time_s,
                    Some((f.error_m[k] * 100.0).clamp(-top, top)),
                )
            })
            .collect();
        for run in segments(&points, PLOT_MAX_GAP_S) {
            chart
                .draw_series(LineSeries::new(run, colour.stroke_width(1)))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// `eval --sim`: runs a scenario, decodes the virtual gateway's bytes with `lighthouse-proto`
/// (the same path as real bytes), and scores one mote against the simulator's truth
/// ([`lighthouse_eval::sim`]).
mod sim_source {
    use super::*;
    use lighthouse_eval::sim::{self, SimRun};
    use lighthouse_sim::Scenario;

    pub(super) fn execute(path: &Path, args: &Args) -> anyhow::Result<Outcome> {
        if !(args.duration.is_finite() && args.duration > 0.0) {
            bail!("--duration must be positive, got {}", args.duration);
        }
        let scenario =
            Scenario::load(path).with_context(|| format!("loading scenario {}", path.display()))?;
        let run = SimRun {
            seed: args.seed,
            duration_s: args.duration,
            mote: args.mote,
        };
        let source = sim::run(scenario, &run)?;
        let applied = args.factory_calibration == FactoryCalibrationMode::Apply;
        let window = pairs(&args.window, "--window")?.first().copied();
        let time_base = EvalConfig {
            truth_offset_s: source.truth.offset_s(),
            ..EvalConfig::default()
        };
        let file_noise: FileNoise = match pairs(&args.noise_window, "--noise-window")?.first() {
            Some(&noise_window) => sim_angle_noise(
                &source,
                &time_base,
                noise_window,
                if applied { &source.calibrations } else { &[] },
            )?,
            None => Default::default(),
        };
        let run = |kind| {
            run_tracker(
                args,
                kind,
                &source.measurements,
                &source.truth,
                &source.poses,
                &time_base,
                window,
                if applied { &source.calibrations } else { &[] },
                &file_noise,
            )
        };
        let evaluation = run(args.tracker)?;
        let paired = match args.paired_with {
            Some(kind) => Some(lighthouse_eval::paired::paired(&evaluation, &run(kind)?)),
            None => None,
        };
        let note = format!(
            "simulated {} s of {} (seed {}), mote {} ({}): {} reports decoded, {} bad frames; \
             clock estimate {:.1} Hz vs true {:.1} Hz ({:+.1} ppm); factory calibration {} ({})",
            args.duration,
            path.display(),
            args.seed,
            args.mote,
            lighthouse_proto::mac::Address::Extended(source.address),
            source.reports,
            source.bad_frames,
            source.rate_hz,
            source.true_hz,
            (source.rate_hz / source.true_hz - 1.0) * 1e6,
            if applied { "applied" } else { "ignored" },
            source.calibration_sources.join(", ")
        );
        let truth_track = if args.plot.is_some() {
            sample_truth(&evaluation, &source.truth)
        } else {
            Vec::new()
        };
        let t = source.security;
        let security = serde_json::json!({
            "refused": {
                "bad_mic": t.bad_mic,
                "unknown_key": t.unknown_key,
                "replayed": t.replayed,
                "unsecured": t.unsecured_refused,
            },
            "attackers_sent": {
                "forged_frames": t.forged_frames_sent,
                "forged_reports": t.forged_reports_sent,
                "replayed_frames": t.replayed_frames_sent,
            },
            "tracked": {
                "forged_reports": t.forged_reports_tracked,
                "duplicate_reports": t.duplicate_reports,
            },
        });
        let note = format!(
            "{note}\nsecurity: refused {} bad MIC, {} unknown key, {} replayed, {} unsecured; \
             attackers sent {} forged frames ({} reports) and {} replayed frames; tracked {} \
             forged reports and {} duplicate reports",
            t.bad_mic,
            t.unknown_key,
            t.replayed,
            t.unsecured_refused,
            t.forged_frames_sent,
            t.forged_reports_sent,
            t.replayed_frames_sent,
            t.forged_reports_tracked,
            t.duplicate_reports
        );
        Ok(Outcome {
            log: None,
            evaluation,
            note: Some(note),
            truth_track,
            extra: vec![("security", security)],
            paired,
        })
    }
}

#[cfg(test)]
mod tests;
