//! Test-only synthetic scenes: the take 5 lighthouse poses, a mote trajectory, and the
//! measurement stream the lighthouses would produce (seeded noise, outliers, dropouts).

use crate::{Axis, Measurement};
use lighthouse_geometry::{FactoryCalibration, LighthousePose, project};
use nalgebra::Point3;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Seconds per sweep slot (1/120 s).
pub const SLOT_S: f64 = 1.0 / 120.0;

/// The calibrated poses of take 5 (`shared/data/take5/lighthouses.json`, served by
/// lighthouse-data).
pub fn take5_poses() -> Vec<LighthousePose> {
    lighthouse_data::poses::take5()
}

/// A point in the take 5 working volume (about 1.2 m below the lighthouses).
pub fn centre() -> Point3<f64> {
    Point3::new(0.55, 1.0, 0.35)
}

/// How the synthetic measurements are corrupted.
#[derive(Debug, Clone, Copy)]
pub struct Noise {
    /// Gaussian angle noise, radians, every stream.
    pub sigma_rad: f64,
    /// Fraction of measurements replaced by an outlier (uniform 3..15 deg error, either sign).
    pub outlier_fraction: f64,
    /// Fraction of measurements dropped.
    pub drop_fraction: f64,
}

/// One synthetic measurement and the true position at its time.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// The measurement as a tracker receives it.
    pub measurement: Measurement,
    /// The true position at the measurement's time.
    pub truth: Point3<f64>,
    /// Whether the measurement was made an outlier.
    pub outlier: bool,
}

/// The measurement stream of `slots` sweep slots (A az, A el, B az, B el, ...) for a mote
/// following `trajectory`, starting at time `t0_s`.
pub fn stream(
    poses: &[LighthousePose],
    trajectory: impl Fn(f64) -> Point3<f64>,
    t0_s: f64,
    slots: usize,
    noise: Noise,
    seed: u64,
) -> Vec<Sample> {
    stream_calibrated(poses, &[], trajectory, t0_s, slots, noise, seed)
}

/// [`stream`] from base stations with factory calibrations: lighthouse `i` measures
/// `calibrations[i].distort_axis(..)` of the ideal angles (missing entries: ideal). The same
/// seed draws the same noise as [`stream`].
pub fn stream_calibrated(
    poses: &[LighthousePose],
    calibrations: &[Option<FactoryCalibration>],
    trajectory: impl Fn(f64) -> Point3<f64>,
    t0_s: f64,
    slots: usize,
    noise: Noise,
    seed: u64,
) -> Vec<Sample> {
    let mut rng = SmallRng::seed_from_u64(seed);
    let gauss = Normal::new(0.0, noise.sigma_rad.max(1e-300)).unwrap();
    let streams = 2 * poses.len();
    let mut out = Vec::with_capacity(slots);
    for slot in 0..slots {
        let stream_index = slot % streams;
        let lighthouse = stream_index / 2;
        let axis = if stream_index.is_multiple_of(2) {
            Axis::Azimuth
        } else {
            Axis::Elevation
        };
        let time_s = t0_s + slot as f64 * SLOT_S;
        let truth = trajectory(time_s);
        let (az, el) = project(&poses[lighthouse], &truth).unwrap();
        let exact = match calibrations.get(lighthouse).copied().flatten() {
            Some(c) => c.distort_axis(axis, [az, el]),
            None if axis == Axis::Azimuth => az,
            None => el,
        };
        if rng.random::<f64>() < noise.drop_fraction {
            continue;
        }
        let outlier = rng.random::<f64>() < noise.outlier_fraction;
        let error = if outlier {
            let magnitude = rng.random_range(3.0f64..15.0).to_radians();
            if rng.random::<bool>() {
                magnitude
            } else {
                -magnitude
            }
        } else if noise.sigma_rad > 0.0 {
            gauss.sample(&mut rng)
        } else {
            0.0
        };
        out.push(Sample {
            measurement: Measurement {
                lighthouse,
                axis,
                angle_rad: exact + error,
                time_s,
            },
            truth,
            outlier,
        });
    }
    out
}

/// Root mean square of 3D errors.
pub fn rmse(errors: &[f64]) -> f64 {
    (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt()
}

/// 3D distance between a fix position and a point.
pub fn error_m(position_m: [f64; 3], truth: &Point3<f64>) -> f64 {
    (Point3::from(position_m) - truth).norm()
}
