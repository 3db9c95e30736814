//! The measurement model of one sweep angle (prediction and analytic Jacobian with respect to
//! the world position) and the position covariance / Cramer-Rao bound of a set of angles.

use crate::Axis;
use lighthouse_geometry::{FactoryCalibration, LighthousePose, image_to_angle};
use nalgebra::{Matrix3, Point3, Vector3};

/// The angle a lighthouse would measure for a world point, with its gradient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnglePrediction {
    /// Predicted sweep angle, radians (seed convention, pi/2 = boresight).
    pub angle_rad: f64,
    /// Gradient of the angle with respect to the world position, rad/m.
    pub gradient: Vector3<f64>,
}

/// `world` in the lighthouse's frame, `None` when it is not strictly in front of the
/// lighthouse or not finite (the same rule as `lighthouse_geometry::project`).
#[inline]
fn in_front(pose: &LighthousePose, world: &Point3<f64>) -> Option<Vector3<f64>> {
    let q = pose.to_lighthouse(world).0;
    (q.z > 0.0 && q.iter().all(|v| v.is_finite())).then_some(q)
}

/// Predicts the sweep angle of `axis` for the world point `world`, with the analytic Jacobian.
///
/// The camera model is the geometry crate's ([`LighthousePose::to_lighthouse`]): with
/// `q = R (X - C)`, the azimuth is `atan(q.x / q.z) + pi/2` and the elevation
/// `atan(q.y / q.z) + pi/2`, so `d angle / d q = (q.z e_axis - n e_z) / (n^2 + q.z^2)` with `n`
/// the numerator, and `d angle / d X = R^T d angle / d q`. `None` when the point is not strictly
/// in front of the lighthouse or not finite (the same rule as `lighthouse_geometry::project`).
#[inline]
pub fn predict_angle(
    pose: &LighthousePose,
    world: &Point3<f64>,
    axis: Axis,
) -> Option<AnglePrediction> {
    let q = in_front(pose, world)?;
    let row = axis.index();
    let numerator = q[row];
    let denominator = numerator * numerator + q.z * q.z;
    let mut gradient_lighthouse = Vector3::zeros();
    gradient_lighthouse[row] = q.z / denominator;
    gradient_lighthouse[2] = -numerator / denominator;
    Some(AnglePrediction {
        angle_rad: image_to_angle(numerator / q.z),
        gradient: pose.rotation_world_to_lighthouse().transpose() * gradient_lighthouse,
    })
}

/// The angle the sweep of `axis` measures for the world point `world` when the lighthouse has
/// the factory calibration `calibration`: `calibration.distort_axis(axis, [az, el])` of the
/// ideal angles, with the gradient chained through the distortion,
/// `d angle / d X = R^T (J_az d az / d q + J_el d el / d q)` with `[J_az, J_el]` the
/// distortion's row for `axis` (analytic). `None` as [`predict_angle`].
#[inline]
pub fn predict_distorted_angle(
    pose: &LighthousePose,
    world: &Point3<f64>,
    axis: Axis,
    calibration: &FactoryCalibration,
) -> Option<AnglePrediction> {
    let q = in_front(pose, world)?;
    let image = [q.x / q.z, q.y / q.z];
    let ideal = image.map(image_to_angle);
    let (angle_rad, [j_az, j_el]) =
        calibration.distort_axis_image_with_gradient(axis, ideal, image);
    // d az / d q = (q.z, 0, -q.x) / (q.x^2 + q.z^2), d el / d q = (0, q.z, -q.y) / (q.y^2 + q.z^2).
    let w_az = j_az / (q.x * q.x + q.z * q.z);
    let w_el = j_el / (q.y * q.y + q.z * q.z);
    let gradient_lighthouse = Vector3::new(q.z * w_az, q.z * w_el, -q.x * w_az - q.y * w_el);
    Some(AnglePrediction {
        angle_rad,
        gradient: pose.rotation_world_to_lighthouse().transpose() * gradient_lighthouse,
    })
}

/// Fisher information of the position from independent angles with Gaussian noise:
/// `sum g g^T / sigma^2` over `(pose, axis, sigma_rad)`. `None` if a point is behind a
/// lighthouse or a sigma is not positive.
pub fn position_information<'a>(
    world: &Point3<f64>,
    angles: impl IntoIterator<Item = (&'a LighthousePose, Axis, f64)>,
) -> Option<Matrix3<f64>> {
    let mut information = Matrix3::zeros();
    for (pose, axis, sigma) in angles {
        if sigma.is_nan() || sigma <= 0.0 {
            return None;
        }
        let prediction = predict_angle(pose, world, axis)?;
        information += prediction.gradient * prediction.gradient.transpose() / (sigma * sigma);
    }
    Some(information)
}

/// The Cramer-Rao lower bound on the position covariance (m^2) from one measurement of each
/// given angle: the inverse of [`position_information`]. `None` if the information is singular
/// (fewer than 3 independent angles).
pub fn position_crb<'a>(
    world: &Point3<f64>,
    angles: impl IntoIterator<Item = (&'a LighthousePose, Axis, f64)>,
) -> Option<Matrix3<f64>> {
    position_information(world, angles)?.try_inverse()
}

#[cfg(test)]
mod tests {
    use super::*;
    use lighthouse_geometry::project;
    use nalgebra::Rotation3;

    fn pose() -> LighthousePose {
        let r = Rotation3::from_euler_angles(3.0, 0.1, -0.2).into_inner();
        LighthousePose::new(r, Point3::new(0.3, 1.0, 1.6)).unwrap()
    }

    fn front_point(pose: &LighthousePose) -> Point3<f64> {
        // 1.2 m along the boresight, a little off axis.
        pose.center_world_m() + pose.direction_to_world(&Vector3::new(0.15, -0.2, 1.2))
    }

    /// `d f / d w_k` by central differences (step 1e-6 m).
    fn central_difference(f: impl Fn(&Point3<f64>) -> f64, w: Point3<f64>, k: usize) -> f64 {
        let h = 1e-6;
        let mut plus = w;
        plus[k] += h;
        let mut minus = w;
        minus[k] -= h;
        (f(&plus) - f(&minus)) / (2.0 * h)
    }

    #[test]
    fn prediction_matches_geometry_project() {
        let pose = pose();
        let w = front_point(&pose);
        let (az, el) = project(&pose, &w).unwrap();
        let p_az = predict_angle(&pose, &w, Axis::Azimuth).unwrap();
        let p_el = predict_angle(&pose, &w, Axis::Elevation).unwrap();
        assert!((p_az.angle_rad - az).abs() < 1e-12);
        assert!((p_el.angle_rad - el).abs() < 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let pose = pose();
        let w = front_point(&pose);
        for axis in [Axis::Azimuth, Axis::Elevation] {
            let g = predict_angle(&pose, &w, axis).unwrap().gradient;
            let a = |p: &Point3<f64>| {
                let (az, el) = project(&pose, p).unwrap();
                if axis == Axis::Azimuth { az } else { el }
            };
            for k in 0..3 {
                let numeric = central_difference(a, w, k);
                assert!(
                    (numeric - g[k]).abs() < 1e-7,
                    "axis {axis:?} k {k}: {numeric} vs {}",
                    g[k]
                );
            }
        }
    }

    #[test]
    fn distorted_prediction_is_the_distortion_of_the_ideal_with_a_chained_jacobian() {
        let pose = pose();
        let w = front_point(&pose);
        let cal = lighthouse_geometry::EXAMPLE_CALIBRATIONS[0];
        let measured = |p: &Point3<f64>, axis: Axis| {
            let (az, el) = project(&pose, p).unwrap();
            cal.distort_axis(axis, [az, el])
        };
        for axis in [Axis::Azimuth, Axis::Elevation] {
            let p = predict_distorted_angle(&pose, &w, axis, &cal).unwrap();
            assert!((p.angle_rad - measured(&w, axis)).abs() < 1e-12);
            let ideal = predict_angle(&pose, &w, axis).unwrap();
            assert!((p.angle_rad - ideal.angle_rad).abs() > 0.01);
            for k in 0..3 {
                let numeric = central_difference(|p| measured(p, axis), w, k);
                assert!(
                    (numeric - p.gradient[k]).abs() < 1e-7,
                    "axis {axis:?} k {k}: {numeric} vs {}",
                    p.gradient[k]
                );
            }
            // The zero calibration gives the ideal model back.
            let zero =
                predict_distorted_angle(&pose, &w, axis, &FactoryCalibration::default()).unwrap();
            assert!((zero.angle_rad - ideal.angle_rad).abs() < 1e-15);
            assert!((zero.gradient - ideal.gradient).norm() < 1e-12);
        }
        let behind = pose.center_world_m() - (w - pose.center_world_m());
        assert!(predict_distorted_angle(&pose, &behind, Axis::Azimuth, &cal).is_none());
    }

    #[test]
    fn behind_has_no_prediction() {
        let pose = pose();
        let w = front_point(&pose);
        let behind = pose.center_world_m() - (w - pose.center_world_m());
        assert!(predict_angle(&pose, &behind, Axis::Azimuth).is_none());
        assert!(predict_angle(&pose, &Point3::new(f64::NAN, 0.0, 0.0), Axis::Azimuth).is_none());
    }

    #[test]
    fn crb_needs_three_independent_angles() {
        let pose = pose();
        let w = front_point(&pose);
        // Two angles of one lighthouse only constrain the direction, not the range.
        let two = [(&pose, Axis::Azimuth, 1e-3), (&pose, Axis::Elevation, 1e-3)];
        assert!(
            position_crb(&w, two).is_none()
                || position_crb(&w, two).unwrap().iter().any(|v| v.abs() > 1e6)
        );
        assert!(position_information(&w, [(&pose, Axis::Azimuth, 0.0)]).is_none());
    }
}
