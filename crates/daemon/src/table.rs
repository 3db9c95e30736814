//! The mote table: per mote the latest angle of each lighthouse and axis with its mote-tick
//! and host times, the tick unwrapping, the last pose, counters and the mote's tracker.
//! Bounded by a cap (the longest-idle motes are evicted when a new one arrives at the cap) and
//! an idle expiry, so a flood of spoofed addresses cannot grow memory.
use std::collections::HashMap;

use lighthouse_track::clock::{TickClock, TickUnwrap};
use lighthouse_track::{Fix, MAX_LIGHTHOUSES, Tracker};

use crate::MoteId;

/// Bytes of one tracked mote besides its tracker, clock estimator and angle slots: the table
/// bucket (key, box pointer, the hash map's control byte) and the boxed entry. (Boxing keeps
/// the table's empty buckets small.) The heap parts are added at run time (`Mote::bytes`:
/// `size_of_val` of the boxed tracker, estimator and slots); the bench measures the whole with
/// a counting allocator.
pub const MOTE_BYTES_ESTIMATE: usize = std::mem::size_of::<MoteId>()
    + std::mem::size_of::<Box<Mote>>()
    + 1
    + std::mem::size_of::<Mote>();

/// The latest angle of one lighthouse axis (24 bytes).
#[derive(Debug, Clone, Copy)]
pub(crate) struct AngleSlot {
    /// The same on the mote's clock, seconds.
    pub mote_s: f64,
    /// Host time the bytes were read, UNIX ns.
    pub host_ns: u64,
    /// Radians; NaN = never measured (since the last reset). f32: 1e-7 rad is 0.1 um at 1 m.
    pub angle_rad: f32,
    /// The mote's raw u32 ticks of its sync pulse, as sent.
    pub mote_ticks: u32,
}

impl AngleSlot {
    pub(crate) const EMPTY: AngleSlot = AngleSlot {
        angle_rad: f32::NAN,
        mote_ticks: 0,
        mote_s: 0.0,
        host_ns: 0,
    };

    pub(crate) fn is_set(&self) -> bool {
        !self.angle_rad.is_nan()
    }
}

/// A [`Fix`] stored compactly (f32 for the quality figures and the covariance, NaN = none).
#[derive(Debug, Clone, Copy)]
pub(crate) struct StoredFix {
    time_s: f64,
    position_m: [f64; 3],
    /// Upper triangle `[xx, xy, xz, yy, yz, zz]` of the symmetric covariance; NaN = none.
    covariance_m2: [f32; 6],
    reprojection_rms_deg: f32,
    ray_distance_m: f32,
    max_age_s: f32,
    method: lighthouse_track::Method,
    lighthouses: lighthouse_track::LighthouseSet,
    quality: lighthouse_track::Quality,
}

impl StoredFix {
    pub(crate) fn new(fix: &Fix) -> StoredFix {
        let opt = |v: Option<f64>| v.map_or(f32::NAN, |v| v as f32);
        StoredFix {
            time_s: fix.time_s,
            position_m: fix.position_m,
            covariance_m2: fix.covariance_m2.map_or([f32::NAN; 6], |c| {
                [c[0][0], c[0][1], c[0][2], c[1][1], c[1][2], c[2][2]].map(|v| v as f32)
            }),
            reprojection_rms_deg: opt(fix.reprojection_rms_deg),
            ray_distance_m: opt(fix.ray_distance_m),
            max_age_s: fix.max_age_s as f32,
            method: fix.method,
            lighthouses: fix.lighthouses,
            quality: fix.quality,
        }
    }

    pub(crate) fn fix(&self) -> Fix {
        let opt = |v: f32| (!v.is_nan()).then_some(f64::from(v));
        Fix {
            time_s: self.time_s,
            position_m: self.position_m,
            covariance_m2: (!self.covariance_m2[0].is_nan()).then(|| {
                let [xx, xy, xz, yy, yz, zz] = self.covariance_m2.map(f64::from);
                [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]
            }),
            method: self.method,
            reprojection_rms_deg: opt(self.reprojection_rms_deg),
            ray_distance_m: opt(self.ray_distance_m),
            max_age_s: f64::from(self.max_age_s),
            lighthouses: self.lighthouses,
            quality: self.quality,
        }
    }

    pub(crate) fn position_m(&self) -> [f64; 3] {
        self.position_m
    }
}

/// The last published fix of a mote (the queryable answers with it).
#[derive(Debug, Clone, Copy)]
pub(crate) struct LastPose {
    pub fix: StoredFix,
    pub seq: u64,
    pub mote_ticks: u64,
    pub host_ns: u64,
    pub gateway: u16,
    /// Ages [az, el] of the latest angles of each lighthouse at the fix (NaN = never measured).
    pub ages_s: [[f32; 2]; MAX_LIGHTHOUSES],
    /// The tick rate that converted the fix's latest angle, Hz.
    pub clock_rate_hz: f64,
    /// Its 1-sigma uncertainty, ppm; NaN = a fixed rate (nothing estimated).
    pub clock_std_ppm: f32,
}

/// The most reports a pending timeline holds (`validation.timeline_confirm_reports` is at most
/// this).
pub const MAX_PENDING_REPORTS: usize = 8;

/// What a confirmed timeline switch does: reset the mote (a restart: time far back), move its
/// time on (a jump ahead), or go back to where its reports are (a rewind: the mote's latest
/// report was ahead of its real time, e.g. one forged frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Switch {
    Restart,
    Jump,
    Rewind,
}

/// Evidence for a new timeline of a mote (a restart, or a jump ahead): the reports that
/// disagree with its current one, held until enough agree with each other.
#[derive(Debug, Clone)]
pub(crate) struct PendingTimeline {
    pub switch: Switch,
    pub reports: Vec<crate::admission::HeldReport>,
}

impl PendingTimeline {
    /// Whether `sync` continues this timeline: a forward step of at most `max_step` ticks
    /// from its latest report.
    pub(crate) fn continues(&self, sync: u32, max_step: u64) -> bool {
        self.reports.last().is_some_and(|last| {
            let step = lighthouse_track::clock::signed_step(last.sync_ticks, sync);
            step > 0 && (step as u64) <= max_step
        })
    }
}

/// Which 802.15.4 sequence numbers of a mote were seen recently: the newest and a bitmap of
/// the 32 before it (an anti-replay window, RFC 4303 section 3.4.3 style), forgotten when the
/// mote was silent for longer than the dedupe window. 8 bytes.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SeqWindow {
    newest: u8,
    /// Bit `i` set: `newest - i` was seen (bit 0 = `newest`); 0 = nothing seen.
    seen: u32,
}

impl SeqWindow {
    /// Marks `seq` seen, `silent_ns` after the mote was last heard; false when it was already
    /// seen (a duplicate). One 32 or more behind the newest is too old to tell, and taken.
    /// After a silence longer than `window_ns` the numbers start over.
    pub(crate) fn accept(&mut self, seq: u8, silent_ns: u64, window_ns: u64) -> bool {
        if self.seen == 0 || silent_ns > window_ns {
            *self = SeqWindow {
                newest: seq,
                seen: 1,
            };
            return true;
        }
        let ahead = seq.wrapping_sub(self.newest) as i8;
        if ahead > 0 {
            self.seen = self.seen.checked_shl(ahead as u32).unwrap_or(0) | 1;
            self.newest = seq;
            return true;
        }
        let behind = u32::from(ahead.unsigned_abs());
        if behind >= 32 {
            // Too far behind to tell: taken (the tick checks judge it). Dropping it would let
            // one forged frame with a sequence number far ahead silence the mote.
            return true;
        }
        let bit = 1u32 << behind;
        if self.seen & bit != 0 {
            return false;
        }
        self.seen |= bit;
        true
    }
}

/// Per-mote counters.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct MoteCounters {
    pub reports: u32,
    pub fixes: u32,
    pub refused_stale: u32,
    pub rejected: u32,
    /// Restarts detected (time running backwards a lot).
    pub restarts: u32,
}

/// One tracked mote.
pub(crate) struct Mote {
    /// Index of the gateway it was last heard through.
    pub gateway: u16,
    /// Host time of its latest report on its timeline (measured), UNIX ns: reports the
    /// tick checks refuse do not keep a mote alive.
    pub last_host_ns: u64,
    pub ticks: TickUnwrap,
    /// Mote time of its latest measurement, seconds (kept non-decreasing).
    pub last_mote_s: f64,
    /// Latest angle per lighthouse (as many as there are poses) and axis.
    pub angles: Box<[[AngleSlot; 2]]>,
    /// The last published fix; its `seq` + 1 is the next fix's sequence number.
    pub last_pose: Option<LastPose>,
    /// Sequence number of the next measurement.
    pub measurement_seq: u64,
    pub counters: MoteCounters,
    pub clock: TickClock,
    pub tracker: Box<dyn Tracker>,
    /// The recent 802.15.4 sequence numbers (framed frames only).
    pub seqs: SeqWindow,
    /// Restarts, jumps or rewinds waiting for confirmation (at most two alternatives, so one
    /// stray report among them does not push out the real one). Boxed: 8 bytes in every mote
    /// (a `Vec` is 24) for what is nearly always empty, within the mote's 1 KiB.
    #[allow(clippy::box_collection)]
    pub pending: Option<Box<Vec<PendingTimeline>>>,
}

/// The empty slots of `lighthouses` lighthouses.
fn empty_angles(lighthouses: usize) -> Box<[[AngleSlot; 2]]> {
    vec![[AngleSlot::EMPTY; 2]; lighthouses.min(MAX_LIGHTHOUSES)].into_boxed_slice()
}

impl Mote {
    pub(crate) fn new(
        gateway: u16,
        host_ns: u64,
        lighthouses: usize,
        clock: TickClock,
        tracker: Box<dyn Tracker>,
    ) -> Mote {
        Mote {
            gateway,
            last_host_ns: host_ns,
            ticks: TickUnwrap::default(),
            last_mote_s: f64::NEG_INFINITY,
            angles: empty_angles(lighthouses),
            last_pose: None,
            measurement_seq: 0,
            counters: MoteCounters::default(),
            clock,
            tracker,
            seqs: SeqWindow::default(),
            pending: None,
        }
    }

    /// Forgets the mote's time base, angles and tracker state (a restart).
    pub(crate) fn reset(&mut self) {
        self.ticks.reset();
        self.last_mote_s = f64::NEG_INFINITY;
        self.angles.fill([AngleSlot::EMPTY; 2]);
        self.tracker.reset();
        self.clock.reset();
    }

    /// Bytes this mote takes: the table entry plus what it owns on the heap (its tracker, clock
    /// estimator and angle slots).
    pub(crate) fn bytes(&self) -> usize {
        MOTE_BYTES_ESTIMATE
            + std::mem::size_of_val(&*self.tracker)
            + self.clock.heap_bytes()
            + std::mem::size_of_val(&*self.angles)
    }

    /// Sequence number of the next fix.
    pub(crate) fn next_fix_seq(&self) -> u64 {
        self.last_pose.map_or(0, |p| p.seq.wrapping_add(1))
    }
}

/// Why a mote left the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Removal {
    /// The table was full and this mote was among the longest idle.
    Evicted,
    /// Silent for longer than the idle expiry.
    Expired,
}

/// The bounded mote table.
pub(crate) struct MoteTable {
    motes: HashMap<MoteId, Box<Mote>>,
    max_motes: usize,
    idle_ns: u64,
}

impl MoteTable {
    pub(crate) fn new(max_motes: usize, idle_expiry_s: f64) -> MoteTable {
        MoteTable {
            motes: HashMap::with_capacity(max_motes.min(4096)),
            max_motes: max_motes.max(1),
            idle_ns: (idle_expiry_s * 1e9) as u64,
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.motes.len()
    }

    pub(crate) fn get(&self, id: &MoteId) -> Option<&Mote> {
        self.motes.get(id).map(|m| &**m)
    }

    pub(crate) fn get_mut(&mut self, id: &MoteId) -> Option<&mut Mote> {
        self.motes.get_mut(id).map(|m| &mut **m)
    }

    pub(crate) fn iter(&self) -> impl Iterator<Item = (&MoteId, &Mote)> {
        self.motes.iter().map(|(id, m)| (id, &**m))
    }

    pub(crate) fn iter_mut(&mut self) -> impl Iterator<Item = (&MoteId, &mut Mote)> {
        self.motes.iter_mut().map(|(id, m)| (id, &mut **m))
    }

    /// Makes room for one more mote: when at the cap, evicts the longest-idle sixteenth of the
    /// table (at least one) in one pass, so a flood costs O(1) amortised per new mote.
    /// `removed` sees each evicted mote's entry before it is dropped.
    pub(crate) fn make_room(&mut self, mut removed: impl FnMut(MoteId, &Mote, Removal)) {
        if self.motes.len() < self.max_motes {
            return;
        }
        let batch = (self.max_motes / 16).max(1);
        let mut idle: Vec<(u64, MoteId)> = self
            .motes
            .iter()
            .map(|(id, m)| (m.last_host_ns, *id))
            .collect();
        let batch = batch.min(idle.len());
        if batch < idle.len() {
            idle.select_nth_unstable(batch - 1);
        }
        for (_, id) in idle.into_iter().take(batch) {
            if let Some(mote) = self.motes.remove(&id) {
                removed(id, &mote, Removal::Evicted);
            }
        }
    }

    pub(crate) fn insert(&mut self, id: MoteId, mote: Mote) -> &mut Box<Mote> {
        self.motes.entry(id).insert_entry(Box::new(mote)).into_mut()
    }

    /// Removes motes silent since before `now_ns - idle expiry`; `removed` sees each entry
    /// before it is dropped.
    pub(crate) fn expire(&mut self, now_ns: u64, mut removed: impl FnMut(MoteId, &Mote, Removal)) {
        let cutoff = now_ns.saturating_sub(self.idle_ns);
        self.motes.retain(|id, m| {
            let keep = m.last_host_ns >= cutoff;
            if !keep {
                removed(*id, m, Removal::Expired);
            }
            keep
        });
    }

    /// Bytes of all motes (see [`Mote::bytes`]).
    pub(crate) fn bytes(&self) -> usize {
        self.motes.values().map(|m| m.bytes()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sequence_window_drops_duplicates_and_accepts_late_frames() {
        let w = 1_000_000_000;
        let mut s = SeqWindow::default();
        assert!(s.accept(250, 0, w));
        assert!(!s.accept(250, 1, w), "the same frame twice");
        assert!(s.accept(252, 1, w));
        assert!(s.accept(251, 1, w), "late but new");
        assert!(!s.accept(251, 1, w));
        // Wraps: 255 -> 3.
        for seq in [253u8, 254, 255, 0, 1, 2, 3] {
            assert!(s.accept(seq, 1, w), "{seq}");
        }
        assert!(!s.accept(255, 1, w), "seen before the wrap");
        // 32 or more behind: too old to tell, taken (the window stays).
        assert!(s.accept(3u8.wrapping_sub(32), 1, w));
        assert!(!s.accept(2, 1, w));
        // After a silence longer than the window the numbers start over.
        assert!(s.accept(3, w + 1, w));
        assert!(!s.accept(3, 0, w));
    }
}
