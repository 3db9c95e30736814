//! Ground truth: for every sweep a mote could see, where it was, the true angle and clock rate,
//! and what its receiver did; plus an index to look truth up by mote, time or sync tick.

use lighthouse_proto::Axis;
use std::collections::HashMap;
use std::io::Write;

/// The truth of one sweep slot for one mote (the sweeping station was in its field of view).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Simulated time of the laser hit (without jitter), seconds.
    pub time_s: f64,
    /// Index of the mote in the scenario (groups expanded in order).
    pub mote: u32,
    /// The mote's EUI-64.
    pub address: u64,
    /// The sweeping station (0 = A).
    pub lighthouse: u8,
    /// The swept rotor.
    pub axis: Axis,
    /// The true sweep angle, radians (seed convention, pi/2 = boresight).
    pub angle_rad: f64,
    /// The mote's position at `time_s`, metres (world frame).
    pub position_m: [f64; 3],
    /// The mote clock's true instantaneous rate, Hz.
    pub clock_hz: f64,
    /// Mote tick of the sweeping station's sync rising edge as the receiver saw it (with
    /// jitter); where it was missed, the tick it would have had without jitter.
    pub sync_tick: u32,
    /// Mote tick of the laser rising edge (with jitter; without if missed).
    pub laser_tick: u32,
    /// Whether the sweeping station's sync pulse was detected.
    pub sync_detected: bool,
    /// Whether the laser pulse was detected.
    pub laser_detected: bool,
    /// Whether a spurious pulse was injected into this slot.
    pub outlier_injected: bool,
    /// Distance from the station, metres.
    pub distance_m: f64,
    /// Angle between the mote's face normal and the station, degrees.
    pub incidence_deg: f64,
}

impl TruthSample {
    /// CSV header matching [`write_csv_row`](Self::write_csv_row).
    pub const CSV_HEADER: &'static str = "time_s,mote,address,lighthouse,axis,angle_rad,x_m,y_m,z_m,clock_hz,sync_tick,laser_tick,sync_detected,laser_detected,outlier,distance_m,incidence_deg";

    /// Writes one CSV row (no header).
    pub fn write_csv_row(&self, out: &mut impl Write) -> std::io::Result<()> {
        let axis = match self.axis {
            Axis::Azimuth => "az",
            Axis::Elevation => "el",
        };
        writeln!(
            out,
            "{:.9},{},{},{},{},{:.9},{:.6},{:.6},{:.6},{:.3},{},{},{},{},{},{:.4},{:.2}",
            self.time_s,
            self.mote,
            lighthouse_proto::mac::Address::Extended(self.address),
            self.lighthouse,
            axis,
            self.angle_rad,
            self.position_m[0],
            self.position_m[1],
            self.position_m[2],
            self.clock_hz,
            self.sync_tick,
            self.laser_tick,
            self.sync_detected as u8,
            self.laser_detected as u8,
            self.outlier_injected as u8,
            self.distance_m,
            self.incidence_deg
        )
    }
}

/// Truth samples indexed by mote, for `eval` and tests.
#[derive(Debug, Default, Clone)]
pub struct TruthIndex {
    per_mote: HashMap<u64, Vec<TruthSample>>,
}

impl TruthIndex {
    /// An empty index.
    pub fn new() -> TruthIndex {
        TruthIndex::default()
    }

    /// Adds samples (any order; kept sorted by time per mote).
    pub fn extend(&mut self, samples: impl IntoIterator<Item = TruthSample>) {
        for s in samples {
            let v = self.per_mote.entry(s.address).or_default();
            if v.last().is_some_and(|l| l.time_s > s.time_s) {
                let at = v.partition_point(|x| x.time_s <= s.time_s);
                v.insert(at, s);
            } else {
                v.push(s);
            }
        }
    }

    /// The motes seen, by address.
    pub fn motes(&self) -> impl Iterator<Item = u64> + '_ {
        self.per_mote.keys().copied()
    }

    /// All samples of one mote, in time order.
    pub fn samples(&self, address: u64) -> &[TruthSample] {
        self.per_mote
            .get(&address)
            .map(Vec::as_slice)
            .unwrap_or(&[])
    }

    /// The sample of the report a mote sent for `lighthouse`/`axis` whose sync rising edge was at
    /// `sync_tick` (within `tolerance_ticks`, wrap-around aware); the closest if several match.
    pub fn find_report(
        &self,
        address: u64,
        lighthouse: u8,
        axis: Axis,
        sync_tick: u32,
        tolerance_ticks: u32,
    ) -> Option<&TruthSample> {
        self.samples(address)
            .iter()
            .filter(|s| s.lighthouse == lighthouse && s.axis == axis)
            .map(|s| {
                (
                    s,
                    s.sync_tick
                        .wrapping_sub(sync_tick)
                        .min(sync_tick.wrapping_sub(s.sync_tick)),
                )
            })
            .filter(|(_, d)| *d <= tolerance_ticks)
            .min_by_key(|(_, d)| *d)
            .map(|(s, _)| s)
    }

    /// The mote's position at simulated time `t_s`, linearly interpolated between samples
    /// (`None` outside the sampled span or for an unknown mote).
    pub fn position_at(&self, address: u64, t_s: f64) -> Option<[f64; 3]> {
        let v = self.samples(address);
        let i = v.partition_point(|s| s.time_s <= t_s);
        if i == 0 {
            return v.first().filter(|s| s.time_s == t_s).map(|s| s.position_m);
        }
        let a = &v[i - 1];
        let Some(b) = v.get(i) else {
            return (a.time_s == t_s).then_some(a.position_m);
        };
        let f = if b.time_s > a.time_s {
            (t_s - a.time_s) / (b.time_s - a.time_s)
        } else {
            0.0
        };
        Some(core::array::from_fn(|k| {
            a.position_m[k] + f * (b.position_m[k] - a.position_m[k])
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, x: f64, sync_tick: u32) -> TruthSample {
        TruthSample {
            time_s: t,
            mote: 0,
            address: 7,
            lighthouse: 1,
            axis: Axis::Elevation,
            angle_rad: 1.5,
            position_m: [x, 0.0, 0.0],
            clock_hz: 10.82e6,
            sync_tick,
            laser_tick: sync_tick.wrapping_add(40_000),
            sync_detected: true,
            laser_detected: true,
            outlier_injected: false,
            distance_m: 0.6,
            incidence_deg: 10.0,
        }
    }

    #[test]
    fn index_interpolates_and_finds_reports() {
        let mut idx = TruthIndex::new();
        idx.extend([
            sample(1.0, 0.0, u32::MAX - 5),
            sample(0.5, -1.0, 100),
            sample(2.0, 1.0, 500_000),
        ]);
        assert_eq!(idx.samples(7).len(), 3);
        assert_eq!(idx.position_at(7, 1.5), Some([0.5, 0.0, 0.0]));
        assert_eq!(idx.position_at(7, 0.75), Some([-0.5, 0.0, 0.0]));
        assert_eq!(idx.position_at(7, 3.0), None);
        assert_eq!(idx.position_at(8, 1.0), None);
        // across the 32-bit wrap
        let s = idx.find_report(7, 1, Axis::Elevation, 3, 10).unwrap();
        assert_eq!(s.time_s, 1.0);
        assert!(idx.find_report(7, 1, Axis::Azimuth, 3, 10).is_none());
        assert!(idx.find_report(7, 1, Axis::Elevation, 1000, 10).is_none());
        let mut csv = Vec::new();
        sample(1.0, 0.0, 5).write_csv_row(&mut csv).unwrap();
        let line = String::from_utf8(csv).unwrap();
        assert_eq!(
            line.split(',').count(),
            TruthSample::CSV_HEADER.split(',').count()
        );
    }
}
