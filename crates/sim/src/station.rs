//! Lighthouse v1 base stations: poses, the sweep slot schedule, sync pulses and their OOTX bits.
//!
//! Timing (paper Table I, FACTS.md §2): every 1/120 s slot each station flashes one sync pulse,
//! station k at `k * sync_spacing` (~417 us) after the slot start, in index order (A before B).
//! The length of a sync pulse encodes `axis`, `data` (one bit of the station's OOTX stream) and
//! `skip` as `3000 + 500 axis + 1000 data + 2000 skip` ticks of 48 MHz. In each slot exactly one
//! station sweeps one rotor (skip = 0); the others flash skip pulses.
//!
//! Schedule for N stations: a cycle of 2N slots, slot `s` is swept by station `(s / 2) % N`
//! along axis `s % 2` (azimuth, then elevation). For N = 2 this is the v1 A/B mode: A-az, A-el,
//! B-az, B-el, each angle at 30 Hz. For N = 3 or 4 the same round robin (each angle at 120/2N Hz)
//! keeps the one property the SCuM firmware relies on: the one non-skip sync of a slot names the
//! sweeping station by its position among the slot's sync pulses. (Real v1 stations cannot run
//! more than two in one space; this is the natural extension, not a replica.)
//! The rotor reaches angle `a` (seed convention, pi/2 = boresight) `a / (2 pi 60)` seconds after
//! the sweeping station's own sync rising edge.

use crate::error::{Result, SimError, invalid};
use lighthouse_geometry::{FactoryCalibration, LighthousePose};
use lighthouse_proto::Axis;
use lighthouse_proto::pulse::{SLOT_S, SWEEP_HZ, SyncBits};
use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Slot timing shared by all stations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimingConfig {
    /// Time between the sync pulses of consecutive stations in one slot, microseconds.
    pub sync_spacing_us: f64,
}

impl Default for TimingConfig {
    fn default() -> Self {
        // 1/20 of a slot: 416.7 us, the ~417 us of FACTS.md §2
        TimingConfig {
            sync_spacing_us: SLOT_S * 1e6 / 20.0,
        }
    }
}

/// One base station as written in a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationConfig {
    /// Display name (`A`, `B`, ...); defaults to the letter of its index.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Rotor centre in the world frame, metres.
    pub center_m: [f64; 3],
    /// World-to-lighthouse rotation `R` (rows), as in `lighthouses.json`. Give this or `look_at_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_world_to_lighthouse: Option<[[f64; 3]; 3]>,
    /// A world point on the boresight (the station faces it, its y axis toward `world_up`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub look_at_m: Option<[f64; 3]>,
    /// The station's OOTX id (serial number); defaults to a value derived from the index.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<u32>,
    /// The station's factory calibration (per rotor: phase, tilt, curve, gibphase, gibmag,
    /// radians, as in the OOTX info block; `lighthouse_geometry::factory`); none = an ideal
    /// pinhole. TOML: `factory_calibration = { axes = [{ phase = .., tilt = .., curve = ..,
    /// gibphase = .., gibmag = .. }, { .. }] }`. The info block carries the values as float16,
    /// and the simulated sweeps are distorted by exactly the transmitted (rounded) values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub factory_calibration: Option<FactoryCalibration>,
}

impl StationConfig {
    /// A station at `center_m` looking at `look_at_m`.
    pub fn looking_at(center_m: [f64; 3], look_at_m: [f64; 3]) -> StationConfig {
        StationConfig {
            name: None,
            center_m,
            rotation_world_to_lighthouse: None,
            look_at_m: Some(look_at_m),
            id: None,
            factory_calibration: None,
        }
    }

    /// Checks the factory calibration: finite, and each value within +-10 (radians; real
    /// stations report a few hundredths, the gibbous phase up to about pi).
    pub fn validate_factory_calibration(&self, index: usize) -> Result<()> {
        let Some(c) = &self.factory_calibration else {
            return Ok(());
        };
        for (rotor, a) in c.axes.iter().enumerate() {
            for (name, v) in [
                ("phase", a.phase),
                ("tilt", a.tilt),
                ("curve", a.curve),
                ("gibphase", a.gibphase),
                ("gibmag", a.gibmag),
            ] {
                if !(v.is_finite() && v.abs() <= 10.0) {
                    return Err(invalid(format!(
                        "station {index}: factory_calibration rotor {rotor} {name} = {v} is not finite or beyond +-10"
                    )));
                }
            }
        }
        Ok(())
    }

    /// The station's pose (`world_up` orients a `look_at_m` station).
    pub fn pose(&self, index: usize, world_up: [f64; 3]) -> Result<LighthousePose> {
        let center = Point3::from(self.center_m);
        let rotation = match (&self.rotation_world_to_lighthouse, &self.look_at_m) {
            (Some(r), None) => Matrix3::from_row_slice(&[
                r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
            ]),
            (None, Some(target)) => look_at(center, Point3::from(*target), Vector3::from(world_up))
                .ok_or_else(|| {
                    invalid(format!(
                        "station {index}: look_at_m equals the centre or lies along world_up"
                    ))
                })?,
            _ => {
                return Err(invalid(format!(
                    "station {index}: give exactly one of rotation_world_to_lighthouse, look_at_m"
                )));
            }
        };
        LighthousePose::new(rotation, center).map_err(|source| SimError::Pose {
            station: index,
            source,
        })
    }

    /// The name, or the letter of the index (A, B, C, D).
    pub fn display_name(&self, index: usize) -> String {
        self.name.clone().unwrap_or_else(|| station_letter(index))
    }
}

/// `A`, `B`, ... for station 0, 1, ...
pub fn station_letter(index: usize) -> String {
    char::from_u32('A' as u32 + (index % 26) as u32)
        .map(String::from)
        .unwrap_or_default()
}

/// World-to-lighthouse rotation of a station at `center` whose +z axis points at `target` and
/// whose +y axis leans toward `up` (x = up x z, y = z x x: a right-handed frame).
fn look_at(center: Point3<f64>, target: Point3<f64>, up: Vector3<f64>) -> Option<Matrix3<f64>> {
    let z = (target - center).try_normalize(1e-12)?;
    let x = up.cross(&z).try_normalize(1e-9)?;
    let y = z.cross(&x);
    Some(Matrix3::from_rows(&[
        x.transpose(),
        y.transpose(),
        z.transpose(),
    ]))
}

/// What happens in one slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SlotPlan {
    /// The station that sweeps.
    pub sweeper: usize,
    /// The rotor it sweeps.
    pub axis: Axis,
}

/// The slot schedule of `stations` base stations (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    stations: usize,
    sync_spacing_s: f64,
}

impl Schedule {
    /// A schedule for `stations` (2..=4) stations whose sync pulses are `sync_spacing_s` apart.
    pub fn new(stations: usize, sync_spacing_s: f64) -> Result<Schedule> {
        if !(1..=4).contains(&stations) {
            return Err(invalid(format!(
                "{stations} stations: the simulator runs 1 to 4"
            )));
        }
        let last_sync_end = (stations - 1) as f64 * sync_spacing_s + 6500.0 / 48.0e6;
        if !(sync_spacing_s > 150e-6 && last_sync_end < 0.3 * SLOT_S) {
            return Err(invalid(format!(
                "sync spacing {sync_spacing_s} s does not fit {stations} stations in a slot"
            )));
        }
        Ok(Schedule {
            stations,
            sync_spacing_s,
        })
    }

    /// Number of stations.
    pub fn stations(&self) -> usize {
        self.stations
    }

    /// Who sweeps which rotor in slot `slot`.
    #[inline]
    pub fn plan(&self, slot: u64) -> SlotPlan {
        let sweeper = ((slot / 2) % self.stations as u64) as usize;
        SlotPlan {
            sweeper,
            axis: Axis::from_bit(slot % 2 == 1),
        }
    }

    /// Start of slot `slot`, seconds.
    #[inline]
    pub fn slot_start_s(&self, slot: u64) -> f64 {
        slot as f64 * SLOT_S
    }

    /// Offset of station `station`'s sync pulse from the slot start, seconds.
    #[inline]
    pub fn sync_offset_s(&self, station: usize) -> f64 {
        station as f64 * self.sync_spacing_s
    }

    /// Time from a sync rising edge to the rotor reaching `angle_rad`.
    #[inline]
    pub fn sweep_delay_s(angle_rad: f64) -> f64 {
        angle_rad / (core::f64::consts::TAU * SWEEP_HZ)
    }

    /// The sync bits station `station` flashes in slot `slot`, carrying OOTX bit `data`.
    #[inline]
    pub fn sync_bits(&self, slot: u64, station: usize, data: bool) -> SyncBits {
        let plan = self.plan(slot);
        SyncBits {
            axis: plan.axis,
            data,
            skip: plan.sweeper != station,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_station_schedule_is_a_a_b_b() {
        let s = Schedule::new(2, 416.7e-6).unwrap();
        let plans: Vec<_> = (0..8).map(|i| s.plan(i)).collect();
        let expect = [
            (0, Axis::Azimuth),
            (0, Axis::Elevation),
            (1, Axis::Azimuth),
            (1, Axis::Elevation),
        ];
        for (i, p) in plans.iter().enumerate() {
            assert_eq!((p.sweeper, p.axis), expect[i % 4]);
        }
        // exactly one non-skip per slot
        for slot in 0..16 {
            let non_skip = (0..2)
                .filter(|&k| !s.sync_bits(slot, k, false).skip)
                .count();
            assert_eq!(non_skip, 1);
        }
        assert!(Schedule::new(5, 416.7e-6).is_err());
        assert!(Schedule::new(4, 2e-3).is_err());
    }

    #[test]
    fn look_at_faces_the_target() {
        let st = StationConfig::looking_at([0.0, 0.0, 1.0], [0.3, 1.0, 0.8]);
        let pose = st.pose(0, [0.0, 0.0, 1.0]).unwrap();
        let (az, el) = lighthouse_geometry::project(&pose, &Point3::new(0.3, 1.0, 0.8)).unwrap();
        assert!((az - core::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((el - core::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // a point above the boresight has y > 0 in the lighthouse frame: elevation above pi/2
        let (_, el_up) = lighthouse_geometry::project(&pose, &Point3::new(0.3, 1.0, 1.0)).unwrap();
        assert!(el_up > core::f64::consts::FRAC_PI_2);
        let bad = StationConfig::looking_at([0.0, 0.0, 1.0], [0.0, 0.0, 2.0]);
        assert!(bad.pose(0, [0.0, 0.0, 1.0]).is_err());
    }
}
