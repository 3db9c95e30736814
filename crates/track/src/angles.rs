//! The most recent angle of each (lighthouse, axis) stream of one mote, with its time, and the
//! selection of a set of them (all, or only the fresh ones) for a DLT fix.

use crate::{Axis, LighthouseSet, MAX_LIGHTHOUSES, Measurement};
use lighthouse_geometry::AngleObservation;

/// One stored angle and its mote time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedAngle {
    /// Sweep angle, radians.
    pub angle_rad: f64,
    /// Mote time of the measurement, seconds.
    pub time_s: f64,
}

/// Whether a measurement can be used at all: a known lighthouse index, a finite time and an
/// angle strictly inside (0, pi) (the sweep range; the seed data has 0, 195, 380 deg values).
#[inline]
pub fn is_usable(measurement: &Measurement, lighthouses: usize) -> bool {
    measurement.lighthouse < lighthouses.min(MAX_LIGHTHOUSES)
        && measurement.time_s.is_finite()
        && measurement.angle_rad.is_finite()
        && measurement.angle_rad > 0.0
        && measurement.angle_rad < core::f64::consts::PI
}

/// How an [`AngleStore`] keeps its angles: `f64` (exact) or `f32`.
pub trait StoredAngle: Copy + core::fmt::Debug + PartialEq + sealed::Sealed {
    /// The value of a stream never measured.
    const EMPTY: Self;
    /// From radians.
    fn store(angle_rad: f64) -> Self;
    /// Radians, `None` for [`StoredAngle::EMPTY`].
    fn load(self) -> Option<f64>;
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f64 {}
    impl Sealed for f32 {}
}

impl StoredAngle for f64 {
    const EMPTY: f64 = f64::NAN;
    #[inline]
    fn store(angle_rad: f64) -> f64 {
        angle_rad
    }
    #[inline]
    fn load(self) -> Option<f64> {
        (!self.is_nan()).then_some(self)
    }
}

impl StoredAngle for f32 {
    const EMPTY: f32 = f32::NAN;
    #[inline]
    fn store(angle_rad: f64) -> f32 {
        angle_rad as f32
    }
    #[inline]
    fn load(self) -> Option<f64> {
        (!self.is_nan()).then_some(f64::from(self))
    }
}

/// The latest angle of every stream (fixed size, no heap; an empty stream is a NaN angle), its
/// angles kept as `A`; the time is always f64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleStore<A: StoredAngle> {
    angles: [[A; 2]; MAX_LIGHTHOUSES],
    times: [[f64; 2]; MAX_LIGHTHOUSES],
}

/// The exact store (16 bytes per stream), for the DLT trackers, whose fixes of noise-free
/// angles are exact.
pub type LatestAngles = AngleStore<f64>;

/// The compact store (12 bytes per stream), for the EKF, which uses stored angles only to
/// (re-)initialise: the f32 rounding (2e-7 rad = 1e-5 deg at the boresight) is 200x finer than
/// the mote's 10 MHz tick (3.8e-5 rad). Issue 14: a mote within 1 KiB with two motion models.
pub type CompactAngles = AngleStore<f32>;

impl<A: StoredAngle> Default for AngleStore<A> {
    fn default() -> Self {
        AngleStore {
            angles: [[A::EMPTY; 2]; MAX_LIGHTHOUSES],
            times: [[f64::NAN; 2]; MAX_LIGHTHOUSES],
        }
    }
}

/// A set of angles chosen for a DLT fix, on the stack.
#[derive(Debug, Clone, Copy)]
pub struct Selection {
    /// The observations; only the first `rows` are meaningful.
    pub observations: [AngleObservation; 2 * MAX_LIGHTHOUSES],
    /// How many observations were chosen.
    pub rows: usize,
    /// Lighthouses that contributed at least one angle.
    pub lighthouses: LighthouseSet,
    /// Lighthouses that contributed both angles.
    pub complete: LighthouseSet,
    /// Time of the oldest chosen angle, seconds.
    pub oldest_time_s: f64,
}

impl Selection {
    /// The chosen observations.
    pub fn observations(&self) -> &[AngleObservation] {
        &self.observations[..self.rows]
    }
}

impl<A: StoredAngle> AngleStore<A> {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Stores a measurement as the latest of its stream (the caller checked [`is_usable`]).
    #[inline]
    pub fn insert(&mut self, measurement: &Measurement) {
        let axis = measurement.axis.index();
        if let (Some(angle), Some(time)) = (
            self.angles.get_mut(measurement.lighthouse),
            self.times.get_mut(measurement.lighthouse),
        ) {
            angle[axis] = A::store(measurement.angle_rad);
            time[axis] = measurement.time_s;
        }
    }

    /// The latest angle of one stream.
    pub fn get(&self, lighthouse: usize, axis: Axis) -> Option<StampedAngle> {
        self.slot(lighthouse, axis.index())
    }

    /// A stored stream as an `Option` (NaN angle = never measured).
    #[inline]
    fn slot(&self, lighthouse: usize, axis: usize) -> Option<StampedAngle> {
        let angle = self.angles.get(lighthouse)?.get(axis)?.load()?;
        Some(StampedAngle {
            angle_rad: angle,
            time_s: self.times[lighthouse][axis],
        })
    }

    /// Forgets every angle.
    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// Chooses the angles of lighthouses `0..lighthouses` whose age at `now_s` is at most
    /// `max_age_s` (every stored angle when `None`). Angles from the future (age < 0, a clock
    /// step backwards) are treated as age 0.
    pub fn select(&self, lighthouses: usize, now_s: f64, max_age_s: Option<f64>) -> Selection {
        let mut selection = Selection {
            observations: [AngleObservation {
                lighthouse: 0,
                axis: Axis::Azimuth,
                angle_rad: core::f64::consts::FRAC_PI_2,
            }; 2 * MAX_LIGHTHOUSES],
            rows: 0,
            lighthouses: LighthouseSet::default(),
            complete: LighthouseSet::default(),
            oldest_time_s: now_s,
        };
        for lighthouse in 0..lighthouses.min(MAX_LIGHTHOUSES) {
            let mut both = true;
            for axis_index in 0..2 {
                let fresh = self
                    .slot(lighthouse, axis_index)
                    .filter(|s| max_age_s.is_none_or(|max| now_s - s.time_s <= max));
                match fresh {
                    Some(s) => {
                        selection.observations[selection.rows] = AngleObservation {
                            lighthouse,
                            axis: if axis_index == 0 {
                                Axis::Azimuth
                            } else {
                                Axis::Elevation
                            },
                            angle_rad: s.angle_rad,
                        };
                        selection.rows += 1;
                        selection.lighthouses.insert(lighthouse);
                        selection.oldest_time_s = selection.oldest_time_s.min(s.time_s);
                    }
                    None => both = false,
                }
            }
            if both {
                selection.complete.insert(lighthouse);
            }
        }
        selection
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(lighthouse: usize, axis: Axis, angle_rad: f64, time_s: f64) -> Measurement {
        Measurement {
            lighthouse,
            axis,
            angle_rad,
            time_s,
        }
    }

    #[test]
    fn keeps_latest_per_stream_and_selects_by_age() {
        let mut store = LatestAngles::new();
        store.insert(&m(0, Axis::Azimuth, 1.0, 0.0));
        store.insert(&m(0, Axis::Azimuth, 1.1, 0.5));
        store.insert(&m(0, Axis::Elevation, 1.2, 0.1));
        store.insert(&m(1, Axis::Azimuth, 1.3, 0.55));
        assert_eq!(store.get(0, Axis::Azimuth).unwrap().angle_rad, 1.1);
        let all = store.select(2, 0.6, None);
        assert_eq!(all.rows, 3);
        assert!(all.complete.contains(0) && !all.complete.contains(1));
        assert_eq!(all.oldest_time_s, 0.1);
        let fresh = store.select(2, 0.6, Some(0.2));
        assert_eq!(fresh.rows, 2);
        assert!(fresh.complete.is_empty());
        assert_eq!(fresh.lighthouses.len(), 2);
        assert_eq!(fresh.oldest_time_s, 0.5);
        // Lighthouses beyond the pose count are not selected.
        assert_eq!(store.select(1, 0.6, None).rows, 2);
        assert!(store.get(1, Axis::Elevation).is_none());
        store.clear();
        assert!(store.get(0, Axis::Azimuth).is_none());
        assert_eq!(store.select(2, 0.6, None).rows, 0);
        assert_eq!(
            std::mem::size_of::<LatestAngles>(),
            16 * 2 * MAX_LIGHTHOUSES
        );
        assert_eq!(
            std::mem::size_of::<CompactAngles>(),
            12 * 2 * MAX_LIGHTHOUSES
        );
        let mut compact = CompactAngles::new();
        compact.insert(&m(0, Axis::Azimuth, 1.1, 0.5));
        let a = compact.get(0, Axis::Azimuth).unwrap();
        assert_eq!((a.angle_rad, a.time_s), (f64::from(1.1f32), 0.5));
        assert!(compact.get(0, Axis::Elevation).is_none());
    }

    #[test]
    fn usable_rejects_bad_values() {
        assert!(is_usable(&m(0, Axis::Azimuth, 1.0, 0.0), 2));
        assert!(!is_usable(&m(2, Axis::Azimuth, 1.0, 0.0), 2));
        assert!(!is_usable(
            &m(0, Axis::Azimuth, 195f64.to_radians(), 0.0),
            2
        ));
        assert!(!is_usable(&m(0, Axis::Azimuth, 0.0, 0.0), 2));
        assert!(!is_usable(&m(0, Axis::Azimuth, f64::NAN, 0.0), 2));
        assert!(!is_usable(&m(0, Axis::Azimuth, 1.0, f64::INFINITY), 2));
    }
}
