//! `lighthouse calibrate`: PnP calibration of every lighthouse from a recorded angle log and the
//! OptiTrack trajectory recorded with it, written as a poses file (format of
//! `shared/data/take5/lighthouses.json`).
//!
//! Each valid angle is paired with the OptiTrack position interpolated at its time
//! (OptiTrack time = `mote_ticks / tick_hz - offset`), so azimuth and elevation need not come
//! in pairs; the correspondences inside `--window` calibrate each lighthouse with
//! [`lighthouse_geometry::pnp::calibrate`] (RANSAC + Levenberg-Marquardt).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use lighthouse_data::angles::SEED_TICK_HZ;
use lighthouse_data::{AngleRow, MotiveTake, NamedPose};
use lighthouse_geometry::pnp::{
    CorrectionFit, Correspondence, PnpConfig, PnpResult, calibrate_with_progress,
    reprojection_errors,
};
use nalgebra::Point3;

/// Arguments of `lighthouse calibrate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Angle log (5-column CSV: azA_deg, elA_deg, azB_deg, elB_deg, mote_ticks).
    #[arg(long)]
    pub angles: PathBuf,
    /// OptiTrack Motive CSV export (format 1.2x) with the receiver's rigid body.
    #[arg(long)]
    pub optitrack: PathBuf,
    /// Clock offset: OptiTrack time = mote_ticks / tick_hz - offset, seconds (take 3: 52.409).
    #[arg(long, allow_negative_numbers = true)]
    pub offset: f64,
    /// Use only angles whose OptiTrack time is in [T0, T1], seconds (the rest is for evaluation).
    #[arg(long, num_args = 2, required = true, value_names = ["T0", "T1"], allow_negative_numbers = true)]
    pub window: Vec<f64>,
    /// Output poses file (JSON).
    #[arg(short = 'o', long)]
    pub output: PathBuf,
    /// Tick rate of the mote's timer, Hz.
    #[arg(long, default_value_t = SEED_TICK_HZ)]
    pub tick_hz: f64,
    /// Inlier threshold of RANSAC and of the final inlier set, degrees.
    #[arg(long, default_value_t = 2.0)]
    pub inlier_deg: f64,
    /// Longest OptiTrack gap to interpolate across, seconds (tracking lost: angle skipped).
    #[arg(long, default_value_t = 0.05)]
    pub max_gap: f64,
    /// Also fit per-axis angle corrections: `gain`, or `gain-and-phase` (experimental: the phase
    /// is nearly a rotation). Printed; the poses file has no field for them.
    #[arg(long, value_enum, default_value_t = Corrections::None)]
    pub axis_corrections: Corrections,
    /// Seed of the RANSAC sampler.
    #[arg(long, default_value_t = 0x5eed)]
    pub seed: u64,
    /// Optionally, the world frame to write the poses in (`--origin/--on-x/--in-xy`, in the
    /// OptiTrack frame; as `lighthouse frame`).
    #[command(flatten)]
    pub frame: crate::frame::FramePointArgs,
}

/// `--axis-corrections` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Corrections {
    /// The pinhole model alone.
    None,
    /// A gain per axis.
    Gain,
    /// A gain and a phase per axis.
    GainAndPhase,
}

impl From<Corrections> for CorrectionFit {
    fn from(c: Corrections) -> Self {
        match c {
            Corrections::None => CorrectionFit::None,
            Corrections::Gain => CorrectionFit::Gain,
            Corrections::GainAndPhase => CorrectionFit::GainAndPhase,
        }
    }
}

/// Correspondences of each lighthouse (index = lighthouse) and what was skipped.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Pairing {
    /// Per lighthouse, the angles in the window with their interpolated OptiTrack position.
    pub per_lighthouse: Vec<Vec<Correspondence>>,
    /// Rows that are not valid measurements (failed packets, bad ticks, angles out of range).
    pub invalid_rows: usize,
    /// Valid angles outside the window.
    pub outside_window: usize,
    /// Per lighthouse, the angles outside the window that have a position (held out: the
    /// calibration's reprojection error on them is printed as a check).
    pub held_out: Vec<Vec<Correspondence>>,
    /// Valid angles in the window without an OptiTrack position (outside the take, or a gap).
    pub no_position: usize,
}

/// Pairs every valid angle whose OptiTrack time lies in `[t0, t1]` with the interpolated
/// position of the rigid body at that time.
pub fn pair(
    rows: &[AngleRow],
    take: &MotiveTake,
    tick_hz: f64,
    offset_s: f64,
    window: (f64, f64),
    max_gap_s: f64,
) -> Pairing {
    let mut out = Pairing::default();
    for row in rows {
        let Some((angle, ticks)) = row.valid() else {
            out.invalid_rows += 1;
            continue;
        };
        let t = f64::from(ticks) / tick_hz - offset_s;
        let inside = t >= window.0 && t <= window.1;
        if !inside {
            out.outside_window += 1;
        }
        let Some(p) = take.position_at(t, max_gap_s) else {
            if inside {
                out.no_position += 1;
            }
            continue;
        };
        let lh = angle.stream.lighthouse;
        let target = if inside {
            &mut out.per_lighthouse
        } else {
            &mut out.held_out
        };
        if target.len() <= lh {
            target.resize_with(lh + 1, Vec::new);
        }
        target[lh].push(Correspondence {
            world: Point3::new(p[0], p[1], p[2]),
            axis: angle.stream.axis,
            angle_rad: angle.rad,
        });
    }
    out
}

/// Name of lighthouse `index` in pose files: A, B, C, ...
fn lighthouse_name(index: usize) -> String {
    match u8::try_from(index) {
        Ok(i) if i < 26 => char::from(b'A' + i).to_string(),
        _ => format!("L{index}"),
    }
}

/// Runs `lighthouse calibrate`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let [t0, t1] = args.window[..] else {
        bail!("--window needs two times, T0 T1");
    };
    if !(t0.is_finite() && t1.is_finite()) || t0 >= t1 {
        bail!("--window: T0 ({t0}) must be before T1 ({t1})");
    }
    if !(args.tick_hz.is_finite() && args.tick_hz > 0.0 && args.offset.is_finite()) {
        bail!("--tick-hz must be positive and --offset finite");
    }
    let rows = lighthouse_data::read_angle_log(&args.angles)?;
    let take = lighthouse_data::read_motive_csv(&args.optitrack)?;
    let pairing = pair(
        &rows,
        &take,
        args.tick_hz,
        args.offset,
        (t0, t1),
        args.max_gap,
    );
    println!(
        "{}: {} rows ({} not valid); window [{t0}, {t1}] s: {} angles outside, {} without an OptiTrack position",
        args.angles.display(),
        rows.len(),
        pairing.invalid_rows,
        pairing.outside_window,
        pairing.no_position
    );
    if pairing.per_lighthouse.is_empty() {
        bail!("no angle in the window has an OptiTrack position: check --offset and --window");
    }
    let config = PnpConfig {
        inlier_threshold_deg: args.inlier_deg,
        seed: args.seed,
        axis_corrections: args.axis_corrections.into(),
        ..PnpConfig::default()
    };
    let mut poses = Vec::new();
    for (index, corr) in pairing.per_lighthouse.iter().enumerate() {
        let name = lighthouse_name(index);
        let result = calibrate_one(&name, corr, &config)
            .with_context(|| format!("calibrating lighthouse {name} ({} angles)", corr.len()))?;
        report(&name, corr, &result);
        if let Some(held) = pairing.held_out.get(index).filter(|h| !h.is_empty()) {
            report_held_out(held, &result);
        }
        let noise = angle_noise(corr, &result);
        if let Some(n) = &noise {
            println!(
                "  angle noise (calibration residuals, 1.4826 x MAD): az {:.3} deg, el {:.3} deg; sample-to-sample az {:.3}, el {:.3} deg ({} + {} residuals)",
                n.residual_std_deg[0],
                n.residual_std_deg[1],
                n.jitter_std_deg[0],
                n.jitter_std_deg[1],
                n.samples[0],
                n.samples[1]
            );
        }
        poses.push(NamedPose {
            name,
            rotation_world_to_lighthouse: *result.pose.rotation_world_to_lighthouse(),
            center_world_m: *result.pose.center_world_m(),
            angle_noise: noise,
        });
    }
    let mut file = lighthouse_data::PosesFile {
        frame: Some(lighthouse_data::poses::DEFAULT_FRAME.to_string()),
        projection: Some(lighthouse_data::poses::DEFAULT_PROJECTION.to_string()),
        world_frame: None,
        lighthouses: poses,
    };
    if let Some((transform, points)) = args.frame.transform()? {
        let change = lighthouse_data::FrameChange {
            method: lighthouse_data::FrameMethod::ThreePoints,
            points_m: Some(points),
            note: Some("applied by lighthouse calibrate".into()),
            applied_utc: crate::frame::now_utc(),
        };
        let moved = crate::frame::reframe(&file, &transform, change, &args.output)?;
        crate::frame::report(&transform, &file, &moved);
        file = moved;
    }
    lighthouse_data::write_poses_file(&args.output, &file)?;
    println!("wrote {}", args.output.display());
    Ok(())
}

/// 1.4826 x the median absolute deviation from the median: a standard deviation that a tenth of
/// gross outliers does not move (Gaussian-consistent).
fn robust_std(values: &[f64]) -> Option<f64> {
    use lighthouse_eval::stats::median;
    let m = median(values)?;
    let deviations: Vec<f64> = values.iter().map(|v| (v - m).abs()).collect();
    median(&deviations).map(|mad| 1.4826 * mad)
}

/// The calibration residuals' statistics per axis (the poses file's `angle_noise`): the robust
/// standard deviation of measured minus predicted angle, and of successive residuals'
/// differences / sqrt 2 (the white part). `None` when an axis has fewer than 10 residuals or a
/// figure is zero.
pub fn angle_noise(corr: &[Correspondence], r: &PnpResult) -> Option<lighthouse_data::AngleNoise> {
    let residuals = reprojection_errors(&r.pose, &r.corrections, corr);
    let mut per_axis: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for (c, e) in corr.iter().zip(residuals) {
        if let Some(e) = e {
            per_axis[c.axis.index()].push(e.to_degrees());
        }
    }
    noise_from_residuals(&per_axis)
}

/// [`angle_noise`] of residuals already computed, degrees, per axis `[azimuth, elevation]`, each
/// in time order.
pub fn noise_from_residuals(per_axis: &[Vec<f64>; 2]) -> Option<lighthouse_data::AngleNoise> {
    let mut residual_std_deg = [0.0; 2];
    let mut jitter_std_deg = [0.0; 2];
    let mut samples = [0; 2];
    for (axis, values) in per_axis.iter().enumerate() {
        if values.len() < 10 {
            return None;
        }
        let differences: Vec<f64> = values.windows(2).map(|w| w[1] - w[0]).collect();
        residual_std_deg[axis] = robust_std(values)?;
        jitter_std_deg[axis] = robust_std(&differences)? / std::f64::consts::SQRT_2;
        samples[axis] = values.len();
    }
    let noise = lighthouse_data::AngleNoise {
        residual_std_deg,
        jitter_std_deg,
        samples,
    };
    noise.is_valid().then_some(noise)
}

/// Calibrates one lighthouse, with a progress bar that appears once it has taken a second.
fn calibrate_one(
    name: &str,
    corr: &[Correspondence],
    config: &PnpConfig,
) -> anyhow::Result<PnpResult> {
    let bar = ProgressBar::with_draw_target(
        Some(config.max_ransac_iterations as u64),
        ProgressDrawTarget::hidden(),
    );
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} RANSAC iterations")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!("lighthouse {name}"));
    let start = Instant::now();
    let mut shown = false;
    let result = calibrate_with_progress(corr, config, |done, bound| {
        if !shown && start.elapsed() > Duration::from_secs(1) {
            bar.set_draw_target(ProgressDrawTarget::stderr());
            shown = true;
        }
        bar.set_length(bound as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    Ok(result?)
}

/// Reprojection of the angles outside the window through the calibrated pose.
fn report_held_out(held: &[Correspondence], r: &PnpResult) {
    let mut errors: Vec<f64> = reprojection_errors(&r.pose, &r.corrections, held)
        .into_iter()
        .map(|e| e.map_or(180.0, |e| e.to_degrees().abs()))
        .collect();
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    let within: Vec<f64> = errors.iter().copied().filter(|e| *e < 10.0).collect();
    let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len().max(1) as f64).sqrt();
    println!(
        "  held out (outside the window): {} angles, median {:.3} deg, RMS {:.3} deg, RMS {:.3} deg without the {} over 10 deg",
        errors.len(),
        median,
        rms(&errors),
        rms(&within),
        errors.len() - within.len()
    );
}

fn report(name: &str, corr: &[Correspondence], r: &PnpResult) {
    let c = r.pose.center_world_m();
    let count_axis = |axis| corr.iter().filter(|k| k.axis == axis).count();
    println!(
        "lighthouse {name}: {} angles ({} az, {} el), {} inliers ({:.1} %), reprojection RMS {:.3} deg (inliers), {:.3} deg (all); centre [{:.4}, {:.4}, {:.4}] m; {} RANSAC + {} LM iterations",
        corr.len(),
        count_axis(lighthouse_geometry::Axis::Azimuth),
        count_axis(lighthouse_geometry::Axis::Elevation),
        r.inlier_count,
        100.0 * r.inlier_count as f64 / corr.len().max(1) as f64,
        r.reprojection_rms_deg,
        r.reprojection_rms_all_deg,
        c.x,
        c.y,
        c.z,
        r.ransac_iterations,
        r.lm_iterations,
    );
    if r.corrections != [lighthouse_geometry::AxisCorrection::IDENTITY; 2] {
        let [az, el] = r.corrections;
        println!(
            "  axis corrections: az gain {:.4} phase {:.3} deg; el gain {:.4} phase {:.3} deg",
            az.gain,
            az.phase_rad.to_degrees(),
            el.gain,
            el.phase_rad.to_degrees()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lighthouse_data::angles::parse_angle_log;
    use lighthouse_data::optitrack::parse_motive_csv;
    use lighthouse_geometry::{LighthousePose, project};
    use std::fmt::Write;
    use std::path::Path;

    /// A synthetic recording: a Motive export of a moving body at 60 Hz and an angle log whose
    /// angles are the projections of the body through two known poses at each angle's time.
    fn synthetic(poses: &[LighthousePose; 2], offset: f64) -> (String, String) {
        let header = "Format Version,1.22,Take Name,synthetic,Capture Frame Rate,60.0,Export Frame Rate,60.0,Length Units,Meters\n\
            \n\
            ,,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body\n\
            ,,body,body,body,body,body,body,body,body\n\
            ,,1,1,1,1,1,1,1,1\n\
            ,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Error Per Marker\n\
            Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,\n";
        let traj = |t: f64| {
            Point3::new(
                0.5 + 0.3 * (0.7 * t).sin(),
                1.0 + 0.25 * (1.1 * t).cos(),
                0.7 + 0.2 * (0.37 * t).sin(),
            )
        };
        let mut motive = header.to_string();
        for f in 0..(60 * 40) {
            let t = f as f64 / 60.0;
            let p = traj(t);
            if (13..18).contains(&(f % 97)) {
                writeln!(motive, "{f},{t:.6},,,,,,,,").unwrap(); // tracking lost for 5 frames
            } else {
                writeln!(
                    motive,
                    "{f},{t:.6},0,0,0,1,{:.9},{:.9},{:.9},0.0001",
                    p.x, p.y, p.z
                )
                .unwrap();
            }
        }
        let mut log = "azA_deg,elA_deg,azB_deg,elB_deg,mote_ticks\n".to_string();
        let mut slot = 0usize;
        let mut t = 0.1;
        while t < 39.0 {
            let stream = slot % 4;
            let (az, el) = project(&poses[stream / 2], &traj(t)).unwrap();
            let deg = if stream.is_multiple_of(2) { az } else { el }.to_degrees();
            let mut cols = [
                "-1000".to_string(),
                "-1000".into(),
                "-1000".into(),
                "-1000".into(),
            ];
            cols[stream] = format!("{deg:.7}");
            let ticks = ((t + offset) * SEED_TICK_HZ).round();
            writeln!(log, "{},{ticks}", cols.join(",")).unwrap();
            if slot % 50 == 7 {
                writeln!(log, "-1000,-1000,-1000,-1000,-1000").unwrap(); // failed packet
            }
            slot += 1;
            t += 1.0 / 120.0;
        }
        (motive, log)
    }

    fn look_at(c: Point3<f64>, target: Point3<f64>) -> LighthousePose {
        let z = (target - c).normalize();
        let x = nalgebra::Vector3::z().cross(&z).normalize();
        let y = z.cross(&x);
        LighthousePose::new(
            nalgebra::Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]),
            c,
        )
        .unwrap()
    }

    #[test]
    fn pairs_and_calibrates_a_synthetic_recording() {
        let truth = [
            look_at(Point3::new(0.3, 1.0, 1.6), Point3::new(0.5, 1.0, 0.7)),
            look_at(Point3::new(0.9, 0.9, 1.7), Point3::new(0.5, 1.0, 0.7)),
        ];
        let offset = 52.409;
        let (motive, log) = synthetic(&truth, offset);
        let rows = parse_angle_log(&log, Path::new("log.csv")).unwrap();
        let take = parse_motive_csv(&motive, None, Path::new("take.csv")).unwrap();
        let pairing = pair(&rows, &take, SEED_TICK_HZ, offset, (0.0, 20.0), 0.05);
        assert_eq!(pairing.per_lighthouse.len(), 2);
        assert!(pairing.invalid_rows > 0 && pairing.outside_window > 0 && pairing.no_position > 0);
        let n: usize = pairing.per_lighthouse.iter().map(Vec::len).sum();
        assert_eq!(
            n + pairing.invalid_rows + pairing.outside_window + pairing.no_position,
            rows.len()
        );
        let held: usize = pairing.held_out.iter().map(Vec::len).sum();
        assert!(held > 0 && held <= pairing.outside_window);
        for (lh, corr) in pairing.per_lighthouse.iter().enumerate() {
            let r = lighthouse_geometry::calibrate(corr, &PnpConfig::default()).unwrap();
            // Angles are written with 7 decimals (1e-7 deg) and positions are linearly
            // interpolated between 60 Hz frames: sub-millimetre agreement is expected.
            let dc = (r.pose.center_world_m() - truth[lh].center_world_m()).norm();
            assert!(dc < 1e-3, "lighthouse {lh}: centre off by {dc} m");
            assert!(r.reprojection_rms_deg < 0.01, "{}", r.reprojection_rms_deg);
        }
        // A wrong offset pairs angles with the wrong positions: the fit degrades clearly.
        let shifted = pair(&rows, &take, SEED_TICK_HZ, offset + 0.5, (0.0, 20.0), 0.05);
        let quick = PnpConfig {
            max_ransac_iterations: 100,
            ..PnpConfig::default()
        };
        let r = lighthouse_geometry::calibrate(&shifted.per_lighthouse[0], &quick);
        assert!(r.is_err() || r.unwrap().reprojection_rms_all_deg > 0.5);
    }

    /// The two stations of the run tests, and `Args` over their synthetic recording written to
    /// a fresh directory named `name` (returned, with the output path).
    fn run_setup(
        name: &str,
        frame: crate::frame::FramePointArgs,
    ) -> (
        [LighthousePose; 2],
        Args,
        std::path::PathBuf,
        std::path::PathBuf,
    ) {
        let truth = [
            look_at(Point3::new(0.3, 1.0, 1.6), Point3::new(0.5, 1.0, 0.7)),
            look_at(Point3::new(0.9, 0.9, 1.7), Point3::new(0.5, 1.0, 0.7)),
        ];
        let (motive, log) = synthetic(&truth, 10.0);
        let dir = std::env::temp_dir().join(format!("lighthouse-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (angles, optitrack, output) = (
            dir.join("angles.csv"),
            dir.join("take.csv"),
            dir.join("poses.json"),
        );
        std::fs::write(&angles, log).unwrap();
        std::fs::write(&optitrack, motive).unwrap();
        let args = Args {
            angles,
            optitrack,
            offset: 10.0,
            window: vec![0.0, 15.0],
            output: output.clone(),
            tick_hz: SEED_TICK_HZ,
            inlier_deg: 2.0,
            max_gap: 0.05,
            axis_corrections: Corrections::None,
            seed: 1,
            frame,
        };
        (truth, args, dir, output)
    }

    #[test]
    fn run_writes_a_readable_poses_file() {
        let (truth, args, dir, output) = run_setup("calibrate-test", Default::default());
        run(args).unwrap();
        let poses = lighthouse_data::read_poses(&output).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!(
            poses.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(),
            ["A", "B"]
        );
        for (p, t) in poses.iter().zip(&truth) {
            assert!((p.center_world_m - t.center_world_m()).norm() < 1e-3);
            assert!(
                (p.rotation_world_to_lighthouse - t.rotation_world_to_lighthouse())
                    .abs()
                    .max()
                    < 1e-3
            );
            // The synthetic angles are exact (to 1e-7 deg): the residuals are the fit's own
            // (the pose within 1e-3, 1e-4 deg), far below any receiver's noise.
            let noise = p.angle_noise.expect("calibrate writes angle_noise");
            assert!(
                noise.residual_std_deg.iter().all(|s| *s < 1e-3),
                "{noise:?}"
            );
            assert!(noise.samples.iter().all(|n| *n > 300), "{noise:?}");
        }
    }

    /// The residual statistics of a known receiver: white noise of 0.2 deg on azimuth, and on
    /// elevation 0.05 deg of white noise on a slow 0.3 deg drift, with 5% gross outliers.
    #[test]
    fn residual_statistics_separate_the_white_part_and_resist_outliers() {
        use rand::{Rng, SeedableRng};
        use rand_distr::{Distribution, Normal};
        let mut rng = rand::rngs::SmallRng::seed_from_u64(9);
        let white = Normal::new(0.0, 1.0).unwrap();
        let mut az = Vec::new();
        let mut el = Vec::new();
        for i in 0..4000 {
            let outlier = |rng: &mut rand::rngs::SmallRng| {
                if rng.random_bool(0.05) {
                    rng.random_range(-20.0..20.0)
                } else {
                    0.0
                }
            };
            az.push(0.2 * white.sample(&mut rng) + outlier(&mut rng));
            let drift = 0.3 * (f64::from(i) / 400.0).sin();
            el.push(drift + 0.05 * white.sample(&mut rng) + outlier(&mut rng));
        }
        let n = noise_from_residuals(&[az, el]).unwrap();
        assert!((n.residual_std_deg[0] / 0.2 - 1.0).abs() < 0.1, "{n:?}");
        // A difference involves two samples, so ~10% of the differences carry an outlier: the
        // MAD moves by ~10% there.
        assert!((n.jitter_std_deg[0] / 0.2 - 1.0).abs() < 0.15, "{n:?}");
        assert!(n.residual_std_deg[1] > 0.15, "{n:?}");
        assert!((n.jitter_std_deg[1] / 0.05 - 1.0).abs() < 0.15, "{n:?}");
        assert_eq!(n.samples, [4000, 4000]);
        // Too few residuals: no figure rather than a guess.
        assert!(noise_from_residuals(&[vec![0.1; 9], vec![0.1; 50]]).is_none());
    }

    #[test]
    fn run_applies_the_frame_points_before_writing() {
        let p = crate::frame::PointArg;
        let frame = crate::frame::FramePointArgs {
            origin: Some(p([0.5, 1.0, 0.0])),
            on_x: Some(p([0.5, 2.0, 0.0])),
            in_xy: Some(p([-0.5, 1.0, 0.0])),
            ..Default::default()
        };
        let (truth, args, dir, output) = run_setup("calibrate-frame-test", frame);
        run(args).unwrap();
        let file = lighthouse_data::read_poses_file(&output).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        let record = file.world_frame.expect("the frame record");
        assert_eq!(record.method, lighthouse_data::FrameMethod::ThreePoints);
        // a quarter turn about z around (0.5, 1, 0): OptiTrack (x, y, z) -> (y - 1, 0.5 - x, z)
        for (p, t) in file.lighthouses.iter().zip(&truth) {
            let c = t.center_world_m();
            let want = Point3::new(c.y - 1.0, 0.5 - c.x, c.z);
            assert!(
                (p.center_world_m - want).norm() < 1e-3,
                "{} vs {want}",
                p.center_world_m
            );
        }
    }

    #[test]
    fn run_rejects_a_bad_window() {
        let args = Args {
            angles: "/nonexistent/a.csv".into(),
            optitrack: "/nonexistent/b.csv".into(),
            offset: 0.0,
            window: vec![5.0, 1.0],
            output: "/nonexistent/o.json".into(),
            tick_hz: SEED_TICK_HZ,
            inlier_deg: 2.0,
            max_gap: 0.05,
            axis_corrections: Corrections::None,
            seed: 1,
            frame: Default::default(),
        };
        let err = run(args).unwrap_err().to_string();
        assert!(err.contains("--window"), "{err}");
    }

    #[test]
    fn names() {
        assert_eq!(lighthouse_name(0), "A");
        assert_eq!(lighthouse_name(1), "B");
        assert_eq!(lighthouse_name(30), "L30");
    }
}
