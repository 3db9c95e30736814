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

/// The latest angle of every stream (fixed size, no heap; an empty stream is a NaN angle, so
/// a stream takes 16 bytes rather than the 24 of an `Option`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatestAngles {
    slots: [[StampedAngle; 2]; MAX_LIGHTHOUSES],
}

/// The stored value of a stream never measured.
const EMPTY: StampedAngle = StampedAngle {
    angle_rad: f64::NAN,
    time_s: f64::NAN,
};

impl Default for LatestAngles {
    fn default() -> Self {
        LatestAngles {
            slots: [[EMPTY; 2]; MAX_LIGHTHOUSES],
        }
    }
}

/// A stored slot as an `Option` (NaN angle = never measured).
#[inline]
fn stored(slot: &StampedAngle) -> Option<StampedAngle> {
    (!slot.angle_rad.is_nan()).then_some(*slot)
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

impl LatestAngles {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Stores a measurement as the latest of its stream (the caller checked [`is_usable`]).
    #[inline]
    pub fn insert(&mut self, measurement: &Measurement) {
        if let Some(lighthouse) = self.slots.get_mut(measurement.lighthouse) {
            lighthouse[measurement.axis.index()] = StampedAngle {
                angle_rad: measurement.angle_rad,
                time_s: measurement.time_s,
            };
        }
    }

    /// The latest angle of one stream.
    pub fn get(&self, lighthouse: usize, axis: Axis) -> Option<StampedAngle> {
        self.slots
            .get(lighthouse)
            .and_then(|l| stored(&l[axis.index()]))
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
        for (lighthouse, streams) in self.slots.iter().enumerate().take(lighthouses) {
            let mut both = true;
            for (axis_index, slot) in streams.iter().enumerate() {
                let fresh =
                    stored(slot).filter(|s| max_age_s.is_none_or(|max| now_s - s.time_s <= max));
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
