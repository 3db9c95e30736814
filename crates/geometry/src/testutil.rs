//! Seeded synthetic scenes shared by the unit tests.

use crate::camera::LighthousePose;
use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, rngs::SmallRng};

/// A lighthouse at `center` looking at `target` (its +z towards the target), rolled by `roll`
/// radians about its boresight.
pub fn look_at(center: Point3<f64>, target: Point3<f64>, roll: f64) -> LighthousePose {
    let z = (target - center).normalize();
    let up = if z.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    let pose = LighthousePose::looking_at(center, target, up).unwrap();
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), roll).into_inner()
        * pose.rotation_world_to_lighthouse();
    LighthousePose::new(r, center).unwrap()
}

/// Seeded scene: `n` lighthouses around a 1 m working volume, looking at its centre.
pub fn scene(rng: &mut SmallRng, n: usize) -> Vec<LighthousePose> {
    let target = Point3::new(0.5, 1.0, 0.7);
    (0..n)
        .map(|i| {
            let phi =
                i as f64 * 2.0 * std::f64::consts::PI / n as f64 + rng.random_range(-0.3..0.3);
            let c = Point3::new(
                0.5 + 1.2 * phi.cos(),
                1.0 + 1.2 * phi.sin(),
                1.6 + rng.random_range(-0.2..0.2),
            );
            look_at(c, target, rng.random_range(-0.5..0.5))
        })
        .collect()
}

/// A random point inside the working volume.
pub fn random_point(rng: &mut SmallRng) -> Point3<f64> {
    Point3::new(
        rng.random_range(0.0..1.0),
        rng.random_range(0.5..1.5),
        rng.random_range(0.3..1.1),
    )
}
