//! The HTC Vive v1 base station's factory calibration: the five OOTX values per rotor (phase,
//! tilt, curve, gibbous phase, gibbous magnitude), the distortion they describe, and its inverse.
//!
//! # Model
//!
//! The measurement model is the one of the Crazyflie firmware,
//! `lighthouseCalibrationMeasurementModelLh1` in bitcraze/crazyflie-firmware
//! `src/utils/src/lighthouse/lighthouse_calibration.c` (a fact used here, not its code). With the
//! ideal angles measured from the boresight, `ax = az - pi/2`, `ay = el - pi/2`, and the image
//! coordinates `y = tan(ax)`, `z = tan(ay)` (Crazyflie frame: `x = 1` forward), the sweep of
//! rotor 0 (azimuth) measures
//!
//! ```text
//! ax' = ax - ( asin(clamp(z tan(tilt0) / sqrt(1 + y^2)))
//!              + phase0 - gibmag0 sin(ax + gibphase0) + curve0 ay^2 )
//! ```
//!
//! and rotor 1 (elevation) the same with `(y, z)` replaced by `(z, -y)` (the Crazyflie calls the
//! model with `(x, z, -y)`), i.e. `ax` and `ay` swapped:
//!
//! ```text
//! ay' = ay - ( asin(clamp(-y tan(tilt1) / sqrt(1 + z^2)))
//!              + phase1 - gibmag1 sin(ay + gibphase1) + curve1 ax^2 )
//! ```
//!
//! `clamp` limits to [-1, 1]. The measured (distorted) angles are then `ax' + pi/2`,
//! `ay' + pi/2` in our convention (pi/2 = boresight, `lighthouse_geometry::camera`).
//!
//! # Convention mapping (and what is not verified)
//!
//! Our azimuth sweep is the Crazyflie's sweep 0 and measures our image `x` (their `y`); our
//! elevation sweep is their sweep 1 and measures our image `y` (their `z`). The Crazyflie's
//! lighthouse frame and its angle signs are not checked against ours on a real station: whether
//! their `+ax` is our `+az` (and `+ay` our `+el`) is an assumption. A sign flip of one axis would
//! flip the sign of the tilt and curve cross terms and of the gibbous phase relation as applied
//! to our frame. The simulator and the trackers use this same module, so they agree with each
//! other exactly; agreement with a real base station is unverified.
//!
//! Typical magnitudes (one real v1 station's OOTX values, from libsurvive's plotting script):
//! phase ~0.03 rad, tilt ~0.008-0.012 rad, curve ~0.001-0.002, gibphase ~ +-1.7 rad,
//! gibmag ~0.007-0.011 rad, i.e. distortions of up to ~2.5 degrees.

use crate::{Axis, GeometryError, Result};
use core::f64::consts::FRAC_PI_2;
use lighthouse_proto::ootx::RotorCalibration;

/// [`FactoryCalibration::correct`] stops after a Newton step at most this large, radians. The
/// iteration converges quadratically: the error left after a step `s` is about `K s^2` with
/// `K = |f''| / (2 |f'|)`, a few 1e-3 for realistic calibrations (gibbous magnitude, curve and
/// tilt terms of ~0.01 against a Jacobian within a few percent of the identity), so below
/// 1e-16 rad here (the tests check the round trip to 1e-12 rad over +-60 degrees). Typically
/// three steps (~0.03 rad, ~1e-5 rad, then below this bound).
pub const CORRECT_STEP_TOLERANCE_RAD: f64 = 1e-7;

/// Most Newton iterations [`FactoryCalibration::correct`] takes.
pub const CORRECT_MAX_ITERATIONS: usize = 20;

/// The largest magnitude of each factory-calibration value a real v1 base station can have
/// (absolute bounds, radians except the curve's 1/rad). One real station's values (the module
/// docs) are phase ~0.03, tilt ~0.01, curve ~0.002, gibbous magnitude ~0.01 and any gibbous
/// phase: the bounds are five to twenty-five times those (phase 0.2 rad = 11.5 deg, tilt and
/// the gibbous magnitude 0.05 rad = 2.9 deg, curve 0.05), the gibbous phase one turn either way.
/// Larger values would be distortions of many degrees that no working station has: such a
/// block is corrupt or forged.
pub const PLAUSIBLE_CALIBRATION: AxisCalibration = AxisCalibration {
    phase: 0.2,
    tilt: 0.05,
    curve: 0.05,
    gibphase: 2.0 * std::f64::consts::PI,
    gibmag: 0.05,
};

/// Factory calibration of one rotor, as the base station's OOTX info block reports it.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisCalibration {
    /// Phase offset, radians (subtracted from the ideal angle).
    pub phase: f64,
    /// Tilt of the laser plane, radians (cross-coupling with the other image coordinate).
    pub tilt: f64,
    /// Curvature of the laser line (coefficient of the other angle squared, 1/rad).
    pub curve: f64,
    /// Phase of the gibbous (sinusoidal) term, radians.
    pub gibphase: f64,
    /// Magnitude of the gibbous (sinusoidal) term, radians.
    pub gibmag: f64,
}

impl AxisCalibration {
    /// The calibration of one rotor from the OOTX values (f32, as the proto decodes them).
    pub fn from_rotor(rotor: &RotorCalibration) -> AxisCalibration {
        AxisCalibration {
            phase: f64::from(rotor.phase),
            tilt: f64::from(rotor.tilt),
            curve: f64::from(rotor.curve),
            gibphase: f64::from(rotor.gibphase),
            gibmag: f64::from(rotor.gibmag),
        }
    }

    /// Whether the calibration does nothing (phase, tilt, curve and gibbous magnitude all zero;
    /// the gibbous phase alone has no effect).
    pub fn is_zero(&self) -> bool {
        self.phase == 0.0 && self.tilt == 0.0 && self.curve == 0.0 && self.gibmag == 0.0
    }

    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        self.phase.is_finite()
            && self.tilt.is_finite()
            && self.curve.is_finite()
            && self.gibphase.is_finite()
            && self.gibmag.is_finite()
    }

    /// The values in the form the model evaluates (the tilt's tangent and the gibbous phase's
    /// sine and cosine computed once).
    #[inline]
    fn prepared(&self) -> Rotor {
        let (sin_gibphase, cos_gibphase) = self.gibphase.sin_cos();
        Rotor {
            phase: self.phase,
            curve: self.curve,
            gibmag: self.gibmag,
            tan_tilt: self.tilt.tan(),
            sin_gibphase,
            cos_gibphase,
        }
    }
}

/// One rotor's calibration prepared for evaluation ([`AxisCalibration::prepared`]).
#[derive(Debug, Clone, Copy)]
struct Rotor {
    phase: f64,
    curve: f64,
    gibmag: f64,
    tan_tilt: f64,
    sin_gibphase: f64,
    cos_gibphase: f64,
}

impl Rotor {
    /// The distorted boresight angle of this rotor and its derivatives.
    ///
    /// `own` is this rotor's ideal boresight angle with its sine and cosine, `other` the other
    /// rotor's, `u_other` the tilt coupling's image coordinate (`z = tan(ay)` for rotor 0,
    /// `-y = -tan(ax)` for rotor 1) and `du_other` its derivative by `other`. Returns the
    /// distorted angle and its derivatives by `own` and by `other`.
    #[inline]
    fn eval(
        &self,
        own: f64,
        [sin_own, cos_own]: [f64; 2],
        other: f64,
        u_other: f64,
        du_other: f64,
    ) -> [f64; 3] {
        // y = tan(own), 1 / sqrt(1 + y^2) = |cos(own)|.
        let t_own = sin_own / cos_own;
        let inv_r = cos_own.abs();
        let s = u_other * self.tan_tilt * inv_r;
        let (comp_tilt, dasin) = if s >= 1.0 {
            (FRAC_PI_2, 0.0)
        } else if s <= -1.0 {
            (-FRAC_PI_2, 0.0)
        } else {
            (s.asin(), 1.0 / (1.0 - s * s).sqrt())
        };
        // d(1/r)/d own = -t / r^3 * (1 + t^2) = -t / r, so d s / d own = -s t.
        let ds_own = -s * t_own;
        let ds_other = self.tan_tilt * inv_r * du_other;
        // sin and cos of own + gibphase.
        let sin_g = sin_own * self.cos_gibphase + cos_own * self.sin_gibphase;
        let cos_g = cos_own * self.cos_gibphase - sin_own * self.sin_gibphase;
        let distorted =
            own - (comp_tilt + self.phase - self.gibmag * sin_g + self.curve * other * other);
        let d_own = 1.0 - (dasin * ds_own - self.gibmag * cos_g);
        let d_other = -(dasin * ds_other + 2.0 * self.curve * other);
        [distorted, d_own, d_other]
    }
}

/// Both rotors' distortion and Jacobian at boresight angles `ax`, `ay` with their sines and
/// cosines: `([d_az, d_el], J)` in boresight angles.
#[inline]
fn evaluate(
    rotors: &[Rotor; 2],
    ax: f64,
    ay: f64,
    sc_x: [f64; 2],
    sc_y: [f64; 2],
) -> ([f64; 2], [[f64; 2]; 2]) {
    let (y, z) = (sc_x[0] / sc_x[1], sc_y[0] / sc_y[1]);
    // Rotor 0: own = ax, other = ay, coupling coordinate z = tan(ay), dz/day = 1 + z^2.
    let [d0, d0_ax, d0_ay] = rotors[0].eval(ax, sc_x, ay, z, 1.0 + z * z);
    // Rotor 1: own = ay, other = ax, coupling coordinate -y = -tan(ax), d(-y)/dax = -(1 + y^2).
    let [d1, d1_ay, d1_ax] = rotors[1].eval(ay, sc_y, ax, -y, -(1.0 + y * y));
    ([d0, d1], [[d0_ax, d0_ay], [d1_ax, d1_ay]])
}

/// Sine and cosine of an angle as an array.
#[inline]
fn sin_cos(a: f64) -> [f64; 2] {
    let (s, c) = a.sin_cos();
    [s, c]
}

/// Sine and cosine of `atan(t)` (in (-pi/2, pi/2)) from `t`: one square root.
#[inline]
fn sin_cos_of_atan(t: f64) -> [f64; 2] {
    let c = 1.0 / (1.0 + t * t).sqrt();
    [t * c, c]
}

/// Two example calibrations (stations A and B) of the size real v1 stations report: the
/// magnitudes of one real station's OOTX values as libsurvive's plotting script lists them
/// (phase ~0.03 rad, tilt ~0.01 rad, curve ~0.002, gibbous ~0.01 rad), different per station
/// and rotor; up to ~2.5 deg of distortion over +-60 deg. For tests, benches and the simulator's
/// calibrated scenario (`docs/accuracy/sim_factory_cal.toml` holds the same values).
pub const EXAMPLE_CALIBRATIONS: [FactoryCalibration; 2] = {
    const fn axis(
        phase: f64,
        tilt: f64,
        curve: f64,
        gibphase: f64,
        gibmag: f64,
    ) -> AxisCalibration {
        AxisCalibration {
            phase,
            tilt,
            curve,
            gibphase,
            gibmag,
        }
    }
    [
        FactoryCalibration {
            axes: [
                axis(0.031, 0.0101, 0.0015, 1.71, 0.0092),
                axis(-0.027, -0.0085, 0.0012, -1.68, 0.0078),
            ],
        },
        FactoryCalibration {
            axes: [
                axis(-0.024, 0.0093, -0.0017, -1.62, 0.0104),
                axis(0.029, 0.0112, 0.0019, 1.75, 0.0071),
            ],
        },
    ]
};

/// The factory calibration of one base station: rotor 0 (azimuth sweep) and rotor 1
/// (elevation sweep). `Default` is the zero calibration (no distortion).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FactoryCalibration {
    /// Rotor 0 (index 0, azimuth) and rotor 1 (index 1, elevation).
    pub axes: [AxisCalibration; 2],
}

impl FactoryCalibration {
    /// The calibration of an OOTX info block's two rotors (`BaseStationInfo::fcal`).
    pub fn from_rotors(rotors: &[RotorCalibration; 2]) -> FactoryCalibration {
        FactoryCalibration {
            axes: [
                AxisCalibration::from_rotor(&rotors[0]),
                AxisCalibration::from_rotor(&rotors[1]),
            ],
        }
    }

    /// Whether the calibration is the identity (both rotors [`AxisCalibration::is_zero`]).
    pub fn is_zero(&self) -> bool {
        self.axes[0].is_zero() && self.axes[1].is_zero()
    }

    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        self.axes[0].is_finite() && self.axes[1].is_finite()
    }

    /// `Ok` when every value is finite and within [`PLAUSIBLE_CALIBRATION`], the bounds of a
    /// physical v1 base station; else which value is out. The daemon applies no block from the
    /// air that fails this.
    pub fn check_plausible(&self) -> Result<(), String> {
        let b = &PLAUSIBLE_CALIBRATION;
        for (rotor, a) in self.axes.iter().enumerate() {
            for (name, value, bound) in [
                ("phase", a.phase, b.phase),
                ("tilt", a.tilt, b.tilt),
                ("curve", a.curve, b.curve),
                ("gibphase", a.gibphase, b.gibphase),
                ("gibmag", a.gibmag, b.gibmag),
            ] {
                if !(value.is_finite() && value.abs() <= bound) {
                    return Err(format!(
                        "rotor {rotor} {name} = {value} is not finite within +-{bound}"
                    ));
                }
            }
        }
        Ok(())
    }

    /// The angles the base station's sweeps measure for a point whose ideal (pinhole) angles are
    /// `ideal = [az, el]` (radians, pi/2 = boresight). Non-finite output for angles outside
    /// (0, pi); never panics.
    pub fn distort(&self, ideal: [f64; 2]) -> [f64; 2] {
        let (d, _) = self.distort_with_jacobian(ideal);
        d
    }

    /// Both rotors prepared for evaluation.
    #[inline]
    fn rotors(&self) -> [Rotor; 2] {
        [self.axes[0].prepared(), self.axes[1].prepared()]
    }

    /// The angle the sweep of `axis` measures for the ideal angles `ideal = [az, el]`.
    pub fn distort_axis(&self, axis: Axis, ideal: [f64; 2]) -> f64 {
        self.distort_axis_with_gradient(axis, ideal).0
    }

    /// The angle the sweep of `axis` measures for the ideal angles `ideal = [az, el]`, and its
    /// gradient `[d/d az, d/d el]` (one row of [`FactoryCalibration::distort_with_jacobian`]).
    pub fn distort_axis_with_gradient(&self, axis: Axis, ideal: [f64; 2]) -> (f64, [f64; 2]) {
        let ax = ideal[0] - FRAC_PI_2;
        let ay = ideal[1] - FRAC_PI_2;
        self.axis_model(axis, ax, ay, sin_cos(ax), sin_cos(ay))
    }

    /// [`FactoryCalibration::distort_axis_with_gradient`] for a caller that already has the
    /// image coordinates `image = [tan(az - pi/2), tan(el - pi/2)]` of `ideal` (saves the
    /// trigonometry of the angles; `image` must belong to `ideal`, both inside (0, pi)).
    #[inline]
    pub fn distort_axis_image_with_gradient(
        &self,
        axis: Axis,
        ideal: [f64; 2],
        image: [f64; 2],
    ) -> (f64, [f64; 2]) {
        let ax = ideal[0] - FRAC_PI_2;
        let ay = ideal[1] - FRAC_PI_2;
        self.axis_model(
            axis,
            ax,
            ay,
            sin_cos_of_atan(image[0]),
            sin_cos_of_atan(image[1]),
        )
    }

    /// One rotor's distorted angle (our convention) and gradient in boresight angles.
    #[inline]
    fn axis_model(
        &self,
        axis: Axis,
        ax: f64,
        ay: f64,
        sc_x: [f64; 2],
        sc_y: [f64; 2],
    ) -> (f64, [f64; 2]) {
        match axis {
            Axis::Azimuth => {
                let z = sc_y[0] / sc_y[1];
                let [d, d_ax, d_ay] = self.axes[0].prepared().eval(ax, sc_x, ay, z, 1.0 + z * z);
                (d + FRAC_PI_2, [d_ax, d_ay])
            }
            Axis::Elevation => {
                let y = sc_x[0] / sc_x[1];
                let [d, d_ay, d_ax] =
                    self.axes[1]
                        .prepared()
                        .eval(ay, sc_y, ax, -y, -(1.0 + y * y));
                (d + FRAC_PI_2, [d_ax, d_ay])
            }
        }
    }

    /// [`FactoryCalibration::distort`] and its Jacobian `J[i][j] = d distorted_i / d ideal_j`
    /// (index 0 = azimuth, 1 = elevation), analytic. Where `clamp` saturates, the tilt term's
    /// derivative is taken as 0.
    pub fn distort_with_jacobian(&self, ideal: [f64; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
        let ax = ideal[0] - FRAC_PI_2;
        let ay = ideal[1] - FRAC_PI_2;
        let (d, j) = evaluate(&self.rotors(), ax, ay, sin_cos(ax), sin_cos(ay));
        ([d[0] + FRAC_PI_2, d[1] + FRAC_PI_2], j)
    }

    /// The ideal angles `[az, el]` whose distortion is `measured` (the inverse of
    /// [`FactoryCalibration::distort`]), by Newton iteration from `measured` with the analytic
    /// Jacobian (a fixed-point step where the Jacobian is singular), until a step is at most
    /// [`CORRECT_STEP_TOLERANCE_RAD`].
    ///
    /// Errors: [`GeometryError::NonFinite`] for a non-finite angle or calibration,
    /// [`GeometryError::InvalidAngle`] for an angle outside (0, pi), and
    /// [`GeometryError::CalibrationNotConverged`] when the iteration leaves the valid range or
    /// does not converge in [`CORRECT_MAX_ITERATIONS`] steps.
    pub fn correct(&self, measured: [f64; 2]) -> Result<[f64; 2]> {
        if !measured[0].is_finite() || !measured[1].is_finite() || !self.is_finite() {
            return Err(GeometryError::NonFinite);
        }
        for (index, &angle_rad) in measured.iter().enumerate() {
            if !(angle_rad > 0.0 && angle_rad < core::f64::consts::PI) {
                return Err(GeometryError::InvalidAngle { index, angle_rad });
            }
        }
        if self.is_zero() {
            return Ok(measured);
        }
        let rotors = self.rotors();
        // Iterate in boresight angles.
        let target = [measured[0] - FRAC_PI_2, measured[1] - FRAC_PI_2];
        let mut x = target;
        let mut residual = f64::INFINITY;
        for _ in 0..CORRECT_MAX_ITERATIONS {
            let (d, j) = evaluate(&rotors, x[0], x[1], sin_cos(x[0]), sin_cos(x[1]));
            let r = [target[0] - d[0], target[1] - d[1]];
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            let step = if det.is_finite() && det.abs() > 1e-6 {
                [
                    (j[1][1] * r[0] - j[0][1] * r[1]) / det,
                    (j[0][0] * r[1] - j[1][0] * r[0]) / det,
                ]
            } else {
                r
            };
            x = [x[0] + step[0], x[1] + step[1]];
            residual = step[0].abs().max(step[1].abs());
            let valid = x.iter().all(|a| a.abs() < FRAC_PI_2);
            if !residual.is_finite() || !valid {
                return Err(GeometryError::CalibrationNotConverged {
                    residual_rad: residual,
                });
            }
            if residual <= CORRECT_STEP_TOLERANCE_RAD {
                return Ok([x[0] + FRAC_PI_2, x[1] + FRAC_PI_2]);
            }
        }
        Err(GeometryError::CalibrationNotConverged {
            residual_rad: residual,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const B: f64 = FRAC_PI_2;

    fn axis(phase: f64, tilt: f64, curve: f64, gibphase: f64, gibmag: f64) -> AxisCalibration {
        AxisCalibration {
            phase,
            tilt,
            curve,
            gibphase,
            gibmag,
        }
    }

    /// One rotor with only `a`, the other zero.
    fn only(rotor: usize, a: AxisCalibration) -> FactoryCalibration {
        let mut c = FactoryCalibration::default();
        c.axes[rotor] = a;
        c
    }

    /// A calibration of the size a real v1 station reports.
    fn realistic() -> FactoryCalibration {
        EXAMPLE_CALIBRATIONS[0]
    }

    #[test]
    fn zero_calibration_is_the_identity() {
        let zero = FactoryCalibration::default();
        assert!(zero.is_zero());
        // Gibbous phase alone does nothing.
        assert!(only(1, axis(0.0, 0.0, 0.0, 1.7, 0.0)).is_zero());
        assert!(!realistic().is_zero());
        for a in [[B, B], [B + 0.9, B - 0.7], [0.3, 2.9]] {
            let d = zero.distort(a);
            assert!((d[0] - a[0]).abs() < 1e-15 && (d[1] - a[1]).abs() < 1e-15);
            assert_eq!(zero.correct(a).unwrap(), a);
            let (_, j) = zero.distort_with_jacobian(a);
            assert!((j[0][0] - 1.0).abs() < 1e-15 && (j[1][1] - 1.0).abs() < 1e-15);
            assert!(j[0][1].abs() < 1e-15 && j[1][0].abs() < 1e-15);
        }
    }

    #[test]
    fn phase_shifts_only_its_own_axis_down() {
        let c = only(0, axis(0.03, 0.0, 0.0, 0.0, 0.0));
        let d = c.distort([B + 0.1, B + 0.2]);
        assert!((d[0] - (B + 0.1 - 0.03)).abs() < 1e-15);
        assert!((d[1] - (B + 0.2)).abs() < 1e-15);
        let c = only(1, axis(-0.02, 0.0, 0.0, 0.0, 0.0));
        let d = c.distort([B + 0.1, B + 0.2]);
        assert!((d[0] - (B + 0.1)).abs() < 1e-15);
        assert!((d[1] - (B + 0.2 + 0.02)).abs() < 1e-15);
    }

    #[test]
    fn tilt_couples_the_other_image_coordinate() {
        // Rotor 0 at ax = 0, ay = 0.3: ax' = -asin(tan(0.3) tan(0.01)) = -0.0030934705461604.
        let c = only(0, axis(0.0, 0.01, 0.0, 0.0, 0.0));
        let d = c.distort([B, B + 0.3]);
        assert!(
            (d[0] - (B - 0.003_093_470_546_160_4)).abs() < 1e-14,
            "{}",
            d[0] - B
        );
        assert!((d[1] - (B + 0.3)).abs() < 1e-15);
        // Off axis the coupling is divided by sqrt(1 + y^2) = 1 / cos(ax):
        // ax' = 0.4 - asin(tan(0.3) tan(0.01) cos(0.4)) = 0.39715072563297776.
        let d = c.distort([B + 0.4, B + 0.3]);
        assert!((d[0] - (B + 0.397_150_725_632_977_76)).abs() < 1e-14);
        // Rotor 1 couples -y: ay' = 0.3 - asin(-tan(0.4) tan(-0.012) cos(0.3)) = 0.29515283088325145.
        let c = only(1, axis(0.0, -0.012, 0.0, 0.0, 0.0));
        let d = c.distort([B + 0.4, B + 0.3]);
        assert!((d[0] - (B + 0.4)).abs() < 1e-15);
        assert!((d[1] - (B + 0.295_152_830_883_251_45)).abs() < 1e-14);
        // Rotor 1 at positive ax and positive tilt: -y tan(tilt1) < 0, so the subtracted term
        // is negative and the measured elevation is larger than the ideal one.
        let c = only(1, axis(0.0, 0.01, 0.0, 0.0, 0.0));
        assert!(c.distort([B + 0.4, B])[1] > B);
    }

    #[test]
    fn curve_is_quadratic_in_the_other_angle() {
        // ax' = ax - curve0 ay^2 = -0.002 * 0.25.
        let c = only(0, axis(0.0, 0.0, 0.002, 0.0, 0.0));
        let d = c.distort([B, B + 0.5]);
        assert!((d[0] - (B - 0.0005)).abs() < 1e-15);
        let d = c.distort([B, B - 0.5]);
        assert!((d[0] - (B - 0.0005)).abs() < 1e-15);
        let c = only(1, axis(0.0, 0.0, 0.002, 0.0, 0.0));
        let d = c.distort([B - 0.5, B + 0.1]);
        assert!((d[1] - (B + 0.1 - 0.0005)).abs() < 1e-15);
    }

    #[test]
    fn gibbous_term_adds_a_sine_of_the_own_angle() {
        // ax' = 0.2 + 0.01 sin(0.2 + 1.7) = 0.20946300087687417.
        let c = only(0, axis(0.0, 0.0, 0.0, 1.7, 0.01));
        let d = c.distort([B + 0.2, B + 0.4]);
        assert!((d[0] - (B + 0.209_463_000_876_874_17)).abs() < 1e-15);
        assert!((d[1] - (B + 0.4)).abs() < 1e-15);
        let c = only(1, axis(0.0, 0.0, 0.0, 1.7, 0.01));
        let d = c.distort([B + 0.4, B + 0.2]);
        assert!((d[1] - (B + 0.209_463_000_876_874_17)).abs() < 1e-15);
    }

    #[test]
    fn distort_axis_matches_distort() {
        let c = realistic();
        let a = [B + 0.3, B - 0.6];
        let d = c.distort(a);
        assert_eq!(c.distort_axis(Axis::Azimuth, a), d[0]);
        assert_eq!(c.distort_axis(Axis::Elevation, a), d[1]);
        // The distortion is of the expected size: a few hundredths of a radian.
        assert!((d[0] - a[0]).abs() > 0.01 && (d[0] - a[0]).abs() < 0.06);
    }

    #[test]
    fn from_rotors_maps_every_field() {
        let r = |k: f32| RotorCalibration {
            phase: 0.01 * k,
            tilt: 0.02 * k,
            curve: 0.03 * k,
            gibphase: 0.04 * k,
            gibmag: 0.05 * k,
        };
        let c = FactoryCalibration::from_rotors(&[r(1.0), r(-2.0)]);
        assert_eq!(c.axes[0].phase, f64::from(0.01f32));
        assert_eq!(c.axes[0].tilt, f64::from(0.02f32));
        assert_eq!(c.axes[0].curve, f64::from(0.03f32));
        assert_eq!(c.axes[0].gibphase, f64::from(0.04f32));
        assert_eq!(c.axes[0].gibmag, f64::from(0.05f32));
        assert_eq!(c.axes[1].phase, f64::from(-0.02f32));
        assert_eq!(c.axes[1].gibmag, f64::from(-0.1f32));
        assert!(FactoryCalibration::from_rotors(&[RotorCalibration::default(); 2]).is_zero());
    }

    #[test]
    fn serde_round_trip() {
        let c = realistic();
        let json = serde_json::to_string(&c).unwrap();
        assert!(json.contains("\"gibphase\""));
        assert_eq!(
            serde_json::from_str::<FactoryCalibration>(&json).unwrap(),
            c
        );
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let c = realistic();
        assert_eq!(c.correct([f64::NAN, B]), Err(GeometryError::NonFinite));
        assert_eq!(c.correct([B, f64::INFINITY]), Err(GeometryError::NonFinite));
        assert!(matches!(
            c.correct([B, -0.1]),
            Err(GeometryError::InvalidAngle { index: 1, .. })
        ));
        let mut nan = c;
        nan.axes[1].curve = f64::NAN;
        assert_eq!(nan.correct([B, B]), Err(GeometryError::NonFinite));
        // An absurd calibration near the edge of the range: no panic, either an error or an
        // exact inverse.
        let wild = FactoryCalibration {
            axes: [
                axis(1.2, 1.5, 3.0, 0.3, 1.4),
                axis(-1.3, -1.5, 4.0, 2.0, 1.2),
            ],
        };
        for m in [[0.05, 3.1], [B, B], [3.0, 0.2], [1e-9, B]] {
            match wild.correct(m) {
                Ok(x) => {
                    let d = wild.distort(x);
                    assert!((d[0] - m[0]).abs() < 1e-9 && (d[1] - m[1]).abs() < 1e-9);
                }
                Err(e) => assert!(matches!(e, GeometryError::CalibrationNotConverged { .. })),
            }
        }
        let _ = wild.distort([0.0, core::f64::consts::PI]);
    }

    fn calibration() -> impl Strategy<Value = FactoryCalibration> {
        let rotor = (
            -0.05..0.05f64,
            -0.015..0.015f64,
            -0.003..0.003f64,
            -3.2..3.2f64,
            -0.012..0.012f64,
        )
            .prop_map(|(phase, tilt, curve, gibphase, gibmag)| {
                axis(phase, tilt, curve, gibphase, gibmag)
            });
        (rotor.clone(), rotor).prop_map(|(a, b)| FactoryCalibration { axes: [a, b] })
    }

    const FOV: f64 = 60.0 * core::f64::consts::PI / 180.0;

    proptest! {
        #[test]
        fn correct_inverts_distort_over_the_field_of_view(
            c in calibration(), ax in -FOV..FOV, ay in -FOV..FOV,
        ) {
            let ideal = [B + ax, B + ay];
            let measured = c.distort(ideal);
            let back = c.correct(measured).unwrap();
            prop_assert!((back[0] - ideal[0]).abs() < 1e-12, "{:?} {:?}", back, ideal);
            prop_assert!((back[1] - ideal[1]).abs() < 1e-12, "{:?} {:?}", back, ideal);
        }

        #[test]
        fn jacobian_matches_finite_differences(
            c in calibration(), ax in -FOV..FOV, ay in -FOV..FOV,
        ) {
            let a = [B + ax, B + ay];
            let (d, j) = c.distort_with_jacobian(a);
            prop_assert_eq!(d, c.distort(a));
            for (i, axis) in [Axis::Azimuth, Axis::Elevation].into_iter().enumerate() {
                let (di, gi) = c.distort_axis_with_gradient(axis, a);
                prop_assert_eq!(di, d[i]);
                prop_assert_eq!(gi, j[i]);
                let image = [ax.tan(), ay.tan()];
                let (dm, gm) = c.distort_axis_image_with_gradient(axis, a, image);
                prop_assert!((dm - di).abs() < 1e-14 && (gm[0] - gi[0]).abs() < 1e-12);
                prop_assert!((gm[1] - gi[1]).abs() < 1e-12);
            }
            let h = 1e-6;
            for k in 0..2 {
                let mut p = a;
                let mut m = a;
                p[k] += h;
                m[k] -= h;
                let (dp, dm) = (c.distort(p), c.distort(m));
                for i in 0..2 {
                    let fd = (dp[i] - dm[i]) / (2.0 * h);
                    prop_assert!((fd - j[i][k]).abs() < 1e-7, "J[{}][{}] {} vs {}", i, k, j[i][k], fd);
                }
            }
        }
    }
}
