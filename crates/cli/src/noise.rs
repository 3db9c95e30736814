//! `lighthouse noise`: the angle noise of stations calibrated elsewhere, measured against
//! reference angles in a window and written into their poses file (`angle_noise`, as
//! `lighthouse calibrate` writes it for the poses it calibrates).
//!
//! The reference angles are the truth-angle CSV of the seed data (`angle,row,time_s,measured_deg,
//! truth_deg`: the motion-capture position projected through the given poses), so the residuals
//! are exactly the calibration residuals of those poses. Only the window is used: evaluate the
//! trackers outside it.

use std::path::PathBuf;

use anyhow::{Context, bail};

/// Arguments of `lighthouse noise`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The poses file (its poses are kept as they are).
    #[arg(long)]
    pub poses: PathBuf,
    /// Reference angles (CSV: angle, row, time_s, measured_deg, truth_deg).
    #[arg(long)]
    pub truth_angles: PathBuf,
    /// Use only the angles whose time is in [T0, T1], seconds (the rest is for evaluation).
    #[arg(long, num_args = 2, required = true, value_names = ["T0", "T1"], allow_negative_numbers = true)]
    pub window: Vec<f64>,
    /// Output poses file: the input with each station's `angle_noise`.
    #[arg(short = 'o', long)]
    pub output: PathBuf,
}

/// Runs `lighthouse noise`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let [t0, t1] = args.window[..] else {
        bail!("--window needs two times, T0 T1");
    };
    if !(t0.is_finite() && t1.is_finite()) || t0 >= t1 {
        bail!("--window: T0 ({t0}) must be before T1 ({t1})");
    }
    let mut file = lighthouse_data::read_poses_file(&args.poses)?;
    let truth = lighthouse_data::read_truth_angles(&args.truth_angles)?;
    let mut residuals: Vec<[Vec<f64>; 2]> = vec![[Vec::new(), Vec::new()]; file.lighthouses.len()];
    let mut used = 0;
    for t in truth.iter().filter(|t| t.time_s >= t0 && t.time_s <= t1) {
        let Some(per_axis) = residuals.get_mut(t.stream.lighthouse) else {
            continue;
        };
        let e = t.measured_deg - t.truth_deg;
        if e.is_finite() {
            per_axis[t.stream.axis.index()].push(e);
            used += 1;
        }
    }
    println!(
        "{}: {} reference angles, {used} in the window [{t0}, {t1}] s",
        args.truth_angles.display(),
        truth.len()
    );
    for (pose, per_axis) in file.lighthouses.iter_mut().zip(&residuals) {
        let noise = crate::calibrate::noise_from_residuals(per_axis).with_context(|| {
            format!(
                "lighthouse {}: too few residuals in the window ({} az, {} el; at least 10 each)",
                pose.name,
                per_axis[0].len(),
                per_axis[1].len()
            )
        })?;
        println!(
            "lighthouse {}: angle noise (1.4826 x MAD of the residuals) az {:.3} deg, el {:.3} deg; sample-to-sample az {:.3}, el {:.3} deg ({} + {} residuals)",
            pose.name,
            noise.residual_std_deg[0],
            noise.residual_std_deg[1],
            noise.jitter_std_deg[0],
            noise.jitter_std_deg[1],
            noise.samples[0],
            noise.samples[1]
        );
        pose.angle_noise = Some(noise);
    }
    lighthouse_data::write_poses_file(&args.output, &file)?;
    println!("wrote {}", args.output.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// A known receiver: white noise of 0.05 deg plus an offset that wanders slowly with a
    /// standard deviation of 0.3 deg: the residual figure is the total, the sample-to-sample
    /// one the white part; the poses are copied unchanged.
    #[test]
    fn writes_the_residual_statistics_of_the_window_into_the_poses_file() {
        let dir = std::env::temp_dir().join(format!("lighthouse-noise-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let poses = dir.join("poses.json");
        std::fs::write(&poses, lighthouse_data::poses::TAKE5_JSON).unwrap();
        let mut rng = rand::rngs::SmallRng::seed_from_u64(3);
        let white = Normal::new(0.0, 0.05).unwrap();
        let mut csv = String::from("angle,row,time_s,measured_deg,truth_deg\n");
        let names = ["azA", "elA", "azB", "elB"];
        for i in 0..8000 {
            let t = f64::from(i) / 120.0;
            let stream = i % 4;
            // a slow offset: 0.3 deg * sqrt(2) * sin, period 7 s, phase per stream
            let slow = 0.3
                * std::f64::consts::SQRT_2
                * (t / 7.0 * std::f64::consts::TAU + stream as f64).sin();
            let truth = 90.0 + 10.0 * (t * 0.3).sin();
            let measured = truth + slow + white.sample(&mut rng);
            csv.push_str(&format!(
                "{},{i},{t},{measured},{truth}\n",
                names[stream as usize]
            ));
        }
        let truth_path = dir.join("truth.csv");
        std::fs::write(&truth_path, csv).unwrap();
        let output = dir.join("out.json");
        run(Args {
            poses: poses.clone(),
            truth_angles: truth_path,
            window: vec![0.0, 40.0],
            output: output.clone(),
        })
        .unwrap();
        let written = lighthouse_data::read_poses_file(&output).unwrap();
        let original = lighthouse_data::read_poses_file(&poses).unwrap();
        for (w, o) in written.lighthouses.iter().zip(&original.lighthouses) {
            assert_eq!(
                w.rotation_world_to_lighthouse,
                o.rotation_world_to_lighthouse
            );
            assert_eq!(w.center_world_m, o.center_world_m);
            let n = w.angle_noise.unwrap();
            for axis in 0..2 {
                // The total: 1.4826 x MAD of a sine of amplitude a is 1.4826 sin(pi/4) a =
                // 1.048 a = 0.445 deg here (with the white part on top: within 10%); the white
                // part 0.05 within 20% (the slow part moves 0.005 deg between samples 33 ms
                // apart).
                assert!((0.40..0.49).contains(&n.residual_std_deg[axis]), "{n:?}");
                assert!((0.04..0.06).contains(&n.jitter_std_deg[axis]), "{n:?}");
                assert!(n.samples[axis] >= 1190, "{n:?}");
            }
        }
        // A window without angles is refused, naming the lighthouse.
        let e = run(Args {
            poses,
            truth_angles: dir.join("truth.csv"),
            window: vec![500.0, 600.0],
            output: dir.join("none.json"),
        })
        .unwrap_err();
        assert!(format!("{e:#}").contains("lighthouse A"), "{e:#}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
