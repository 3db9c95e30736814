//! The two-lighthouse state machine: classified pulses in, one report per measured sweep out.
//!
//! Lighthouse v1 with two stations (FACTS.md §2-3): every 1/120 s slot starts with a sync flash
//! of station A and, ~417 us later, one of station B. Exactly one of the two has its `skip` bit
//! clear: that station sweeps in this slot. So a non-skip sync followed by a skip sync means A
//! sweeps next, a skip followed by a non-skip means B sweeps (scum-test-code `lighthouse.c`).
//! The sweep is timed from the sweeping station's own sync rising edge to the laser rising edge.
//!
//! Beyond the seed's per-axis state machines this one
//! - keeps a *slot reference* (the tick of a recent slot start and a measured slot length), so a
//!   slot whose other sync was lost is still attributed right: a lone non-skip sync at the slot's
//!   start is A's, one ~417 us into the slot is B's; a sync at any other phase is spurious and
//!   ignored;
//! - handles a single station (every sync non-skip, one per slot): after
//!   [`SINGLE_STATION_SYNCS`] syncs without any skip, phase-consistent non-skip syncs sweep as A;
//! - waits for the end of the sweep window before reporting, so several laser-class pulses in one
//!   sweep (reflections, noise) can be told apart by the previous sweep of the same station and
//!   axis, or dropped, instead of reporting the first one blindly;
//! - never reports a laser that has no fresh sync of its own slot (a lost sync loses the sweep).
//!
//! All ticks are `u32` of the mote's free-running RF timer and all differences use wrapping
//! arithmetic, so a counter wrap in the middle of a sweep is harmless.

use crate::config::Timing;
use lighthouse_proto::Axis;
use lighthouse_proto::pulse::{PulseClass, SyncBits};

/// Lighthouse index of station A (the one whose sync opens every slot).
pub const LIGHTHOUSE_A: u8 = 0;
/// Lighthouse index of station B (its sync comes ~417 us after A's).
pub const LIGHTHOUSE_B: u8 = 1;

/// Syncs without a skip bit after which the mote assumes a single station.
pub const SINGLE_STATION_SYNCS: u8 = 8;

/// How many slots a slot reference stays usable: beyond this an error of the slot-length
/// estimate could move the predicted phase by more than the tolerance.
const MAX_REFERENCE_SLOTS: u64 = 16;

/// Laser candidates remembered per sweep.
const MAX_CANDIDATES: usize = 4;

/// One measured sweep: what the mote reports for every laser hit it can attribute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Report {
    /// 0 = station A, 1 = station B.
    pub lighthouse: u8,
    /// Which rotor swept.
    pub axis: Axis,
    /// RF-timer tick of the sweeping station's sync rising edge.
    pub sync_ticks: u32,
    /// Ticks from that sync rising edge to the laser rising edge.
    pub sweep_ticks: u32,
    /// The OOTX data bit of that sync.
    pub ootx_bit: bool,
}

/// Counters of the state machine (folded into [`crate::MoteStats`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackerStats {
    /// Sync pulses seen.
    pub syncs: u32,
    /// Syncs ignored: at a phase no station sends one, or a third sync in one slot.
    pub spurious_syncs: u32,
    /// Slots whose two syncs were both skip or both non-skip (sweep dropped).
    pub sync_conflicts: u32,
    /// Laser pulses outside any open sweep window (no fresh sync).
    pub stray_lasers: u32,
    /// Sweeps with several laser candidates that could not be told apart (dropped).
    pub ambiguous_sweeps: u32,
    /// Sweeps dropped by the optional delta filter.
    pub filtered_reports: u32,
    /// Sweeps announced by a sync that got no laser hit.
    pub empty_sweeps: u32,
    /// Sweeps reported.
    pub reports: u32,
}

#[derive(Debug, Clone, Copy)]
struct OpenSweep {
    lighthouse: u8,
    axis: Axis,
    sync: u32,
    data: bool,
    candidates: [u32; MAX_CANDIDATES],
    count: u8,
}

impl OpenSweep {
    fn new(lighthouse: u8, bits: SyncBits, sync: u32) -> OpenSweep {
        OpenSweep {
            lighthouse,
            axis: bits.axis,
            sync,
            data: bits.data,
            candidates: [0; MAX_CANDIDATES],
            count: 0,
        }
    }
}

/// The first sync of the current slot (or a stand-in once the slot's pair is complete).
#[derive(Debug, Clone, Copy)]
struct SlotFirst {
    tick: u32,
    bits: SyncBits,
    /// The slot already has its second sync: any further sync in the pair window is spurious.
    paired: bool,
}

/// Where a sync falls relative to the slot reference.
enum Phase {
    /// No usable reference.
    Unknown,
    /// At a slot start: station A's sync.
    SlotStart,
    /// ~417 us into a slot: station B's sync.
    Second,
    /// Anywhere else: no station sends a sync there.
    Unexpected,
}

/// Pulses in, [`Report`]s out. Time only moves through the ticks passed in.
#[derive(Debug, Clone)]
pub struct SweepTracker {
    timing: Timing,
    /// Measured slot length in ticks (starts at the nominal one).
    slot_ticks: u32,
    slot_measured: bool,
    /// Measured spacing of B's sync after A's (starts at the nominal ~417 us).
    pair_ticks: u32,
    pair_measured: bool,
    pair_rejects: u8,
    /// Tick of a recent slot start.
    reference: Option<u32>,
    first: Option<SlotFirst>,
    sweep: Option<OpenSweep>,
    syncs_since_skip: u8,
    /// Last non-skip sync seen without a reference (single-station lock-in).
    lone_candidate: Option<u32>,
    unexpected_in_row: u8,
    /// Last sweep per lighthouse and axis (disambiguation and the delta filter).
    last_sweep: [[Option<u32>; 2]; 2],
    stats: TrackerStats,
}

impl SweepTracker {
    pub(crate) fn new(timing: Timing) -> SweepTracker {
        SweepTracker {
            timing,
            slot_ticks: timing.slot,
            slot_measured: false,
            pair_ticks: timing.pair_offset,
            pair_measured: false,
            pair_rejects: 0,
            reference: None,
            first: None,
            sweep: None,
            syncs_since_skip: 0,
            lone_candidate: None,
            unexpected_in_row: 0,
            last_sweep: [[None; 2]; 2],
            stats: TrackerStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> TrackerStats {
        self.stats
    }

    /// The measured slot length in ticks (the nominal one until two slot starts were seen).
    pub fn slot_ticks(&self) -> u32 {
        self.slot_ticks
    }

    /// Let time pass up to `now`: close a sweep whose window is over, forget stale references.
    pub fn advance(&mut self, now: u32, out: &mut impl FnMut(Report)) {
        if let Some(sweep) = self.sweep
            && now.wrapping_sub(sweep.sync) > self.timing.sweep_max
        {
            self.sweep = None;
            self.finish(sweep, out);
        }
        if let Some(first) = self.first
            && now.wrapping_sub(first.tick) > self.timing.pair_max
        {
            self.first = None;
        }
        if let Some(reference) = self.reference {
            let age = now.wrapping_sub(reference) as u64;
            if age > MAX_REFERENCE_SLOTS * self.slot_ticks as u64 + self.slot_ticks as u64 / 2 {
                self.reference = None;
            }
        }
    }

    /// A classified pulse whose rising edge was at `rise`. Call [`Self::advance`] with `rise`
    /// first so windows that closed before this pulse are handled.
    pub fn on_pulse(&mut self, rise: u32, class: PulseClass, out: &mut impl FnMut(Report)) {
        match class {
            PulseClass::Invalid => {}
            PulseClass::Laser => self.on_laser(rise),
            PulseClass::Sync(bits) => self.on_sync(rise, bits, out),
        }
    }

    /// Close any open sweep now (e.g. before the mote stops), reporting it if it has a hit.
    pub fn close_sweep(&mut self, out: &mut impl FnMut(Report)) {
        if let Some(sweep) = self.sweep.take() {
            self.finish(sweep, out);
        }
    }

    fn on_laser(&mut self, rise: u32) {
        if let Some(sweep) = self.sweep.as_mut() {
            let dt = rise.wrapping_sub(sweep.sync);
            if dt >= self.timing.sweep_min && dt <= self.timing.sweep_max {
                if let Some(slot) = sweep.candidates.get_mut(sweep.count as usize) {
                    *slot = dt;
                }
                sweep.count = sweep.count.saturating_add(1);
                return;
            }
        }
        self.stats.stray_lasers += 1;
    }

    fn on_sync(&mut self, tick: u32, bits: SyncBits, out: &mut impl FnMut(Report)) {
        self.stats.syncs += 1;
        if bits.skip {
            self.syncs_since_skip = 0;
        } else {
            self.syncs_since_skip = self.syncs_since_skip.saturating_add(1);
        }

        // The second sync of the current slot?
        if let Some(first) = self.first {
            let dt = tick.wrapping_sub(first.tick);
            if dt < self.timing.pair_min {
                // two syncs at one slot start: one is spurious and nothing tells which, so the
                // slot is given up (its second sync, too, will find the slot `paired`)
                self.stats.spurious_syncs += 1;
                self.sweep = None;
                self.first = Some(SlotFirst {
                    paired: true,
                    ..first
                });
                return;
            }
            if dt <= self.timing.pair_max {
                if first.paired {
                    // a third sync in one slot: one of them is spurious, trust none
                    self.stats.spurious_syncs += 1;
                    self.sweep = None;
                } else {
                    self.resolve_pair(first, tick, bits);
                }
                return;
            }
        }

        match self.phase(tick) {
            Phase::SlotStart => self.slot_start(tick, bits, out),
            Phase::Second => self.lone_second(tick, bits, out),
            Phase::Unknown => self.slot_start_unlocked(tick, bits, out),
            Phase::Unexpected => {
                self.stats.spurious_syncs += 1;
                self.unexpected_in_row = self.unexpected_in_row.saturating_add(1);
                if self.unexpected_in_row >= 3 {
                    // the reference is lost (clock jump, long occlusion): start over from here
                    self.reference = None;
                    self.slot_start_unlocked(tick, bits, out);
                }
            }
        }
    }

    fn phase(&self, tick: u32) -> Phase {
        let Some(reference) = self.reference else {
            return Phase::Unknown;
        };
        let slot = self.slot_ticks as u64;
        if slot == 0 {
            return Phase::Unknown;
        }
        let dt = tick.wrapping_sub(reference) as u64;
        let k = (dt + slot / 2) / slot;
        if k > MAX_REFERENCE_SLOTS {
            return Phase::Unknown;
        }
        let rem = dt as i64 - (k * slot) as i64;
        let t = &self.timing;
        // once the slot length is measured the predicted phase is good to a few microseconds per
        // slot, so a spurious sync near (but not at) a slot start is not taken for one
        let tol = if self.slot_measured {
            (t.phase_tol_measured + k * t.phase_tol_per_slot as u64).min(t.phase_tol as u64)
        } else {
            t.phase_tol as u64
        };
        let second = if self.pair_measured {
            rem.abs_diff(self.pair_ticks as i64) <= tol
        } else {
            rem >= t.pair_min as i64 && rem <= t.pair_max as i64
        };
        if rem.unsigned_abs() <= tol {
            Phase::SlotStart
        } else if second {
            Phase::Second
        } else {
            Phase::Unexpected
        }
    }

    /// Move the slot reference to a new slot start, measuring the slot length on the way.
    fn set_reference(&mut self, tick: u32) {
        if let Some(old) = self.reference {
            let slot = self.slot_ticks as u64;
            let dt = tick.wrapping_sub(old) as u64;
            if let Some(k) = (dt + slot / 2).checked_div(slot) {
                let rem = dt as i64 - (k * slot) as i64;
                if (1..=MAX_REFERENCE_SLOTS).contains(&k)
                    && rem.unsigned_abs() <= self.timing.phase_tol as u64
                {
                    let measured = dt / k;
                    let next = if self.slot_measured {
                        (7 * slot + measured + 4) / 8
                    } else {
                        measured
                    };
                    self.slot_ticks = u32::try_from(next).unwrap_or(self.slot_ticks);
                    self.slot_measured = true;
                }
            }
        }
        self.reference = Some(tick);
    }

    /// A sync at a slot start (phase confirmed by the reference): station A's.
    fn slot_start(&mut self, tick: u32, bits: SyncBits, out: &mut impl FnMut(Report)) {
        self.close_sweep(out);
        self.unexpected_in_row = 0;
        self.first = Some(SlotFirst {
            tick,
            bits,
            paired: false,
        });
        self.set_reference(tick);
        // Non-skip: A sweeps (B's skip sync may follow and confirm it, or may have been lost).
        // Skip: B sweeps if its sync comes; nothing is open until then.
        self.sweep = (!bits.skip).then(|| OpenSweep::new(LIGHTHOUSE_A, bits, tick));
    }

    /// A sync without a slot reference: remember it, open nothing unless single-station mode
    /// has locked on (without a reference a lone non-skip sync could be A's or B's).
    fn slot_start_unlocked(&mut self, tick: u32, bits: SyncBits, out: &mut impl FnMut(Report)) {
        self.close_sweep(out);
        self.unexpected_in_row = 0;
        self.first = Some(SlotFirst {
            tick,
            bits,
            paired: false,
        });
        if bits.skip || self.syncs_since_skip < SINGLE_STATION_SYNCS {
            self.lone_candidate = None;
            return;
        }
        // single station: two non-skip syncs a whole number of slots apart lock the phase
        if let Some(candidate) = self.lone_candidate {
            self.reference = Some(candidate);
            if matches!(self.phase(tick), Phase::SlotStart) {
                self.set_reference(tick);
                self.sweep = Some(OpenSweep::new(LIGHTHOUSE_A, bits, tick));
                self.lone_candidate = None;
                return;
            }
            self.reference = None;
        }
        self.lone_candidate = Some(tick);
    }

    /// A sync ~417 us into a slot whose first sync was lost: station B's.
    fn lone_second(&mut self, tick: u32, bits: SyncBits, out: &mut impl FnMut(Report)) {
        self.close_sweep(out);
        self.unexpected_in_row = 0;
        if self.syncs_since_skip >= SINGLE_STATION_SYNCS {
            // a single station sends no second sync
            self.stats.spurious_syncs += 1;
            return;
        }
        self.first = Some(SlotFirst {
            tick: tick.wrapping_sub(self.timing.pair_offset),
            bits,
            paired: true,
        });
        // Non-skip: B sweeps. Skip: A should have swept, but its sync was lost.
        self.sweep = (!bits.skip).then(|| OpenSweep::new(LIGHTHOUSE_B, bits, tick));
    }

    /// The slot's two syncs: decide who sweeps.
    fn resolve_pair(&mut self, first: SlotFirst, tick: u32, bits: SyncBits) {
        self.unexpected_in_row = 0;
        self.first = Some(SlotFirst {
            paired: true,
            ..first
        });
        // B's sync follows A's at a fixed offset: once measured, a pair at another spacing has a
        // spurious member (which one is unknown, so the slot is dropped); three such pairs in a
        // row mean the measurement was wrong and it starts over
        let spacing = tick.wrapping_sub(first.tick);
        if self.pair_measured && spacing.abs_diff(self.pair_ticks) > self.timing.pair_tol {
            self.pair_rejects = self.pair_rejects.saturating_add(1);
            if self.pair_rejects < 3 {
                self.stats.spurious_syncs += 1;
                self.sweep = None;
                return;
            }
            self.pair_measured = false;
        }
        self.pair_rejects = 0;
        self.pair_ticks = if self.pair_measured {
            u32::try_from((7 * self.pair_ticks as u64 + spacing as u64 + 4) / 8).unwrap_or(spacing)
        } else {
            spacing
        };
        self.pair_measured = true;
        self.set_reference(first.tick);
        self.sweep = match (first.bits.skip, bits.skip) {
            (false, true) => Some(OpenSweep::new(LIGHTHOUSE_A, first.bits, first.tick)),
            (true, false) => Some(OpenSweep::new(LIGHTHOUSE_B, bits, tick)),
            _ => {
                self.stats.sync_conflicts += 1;
                None
            }
        };
    }

    fn finish(&mut self, sweep: OpenSweep, out: &mut impl FnMut(Report)) {
        let lh = (sweep.lighthouse as usize).min(1);
        let axis = sweep.axis.index();
        let previous = self.last_sweep[lh][axis];
        let count = sweep.count as usize;
        let chosen = match count {
            0 => {
                self.stats.empty_sweeps += 1;
                return;
            }
            1 => Some(sweep.candidates[0]),
            n if n <= MAX_CANDIDATES => previous.and_then(|p| {
                sweep.candidates[..n]
                    .iter()
                    .copied()
                    .min_by_key(|&c| c.abs_diff(p))
                    .filter(|&c| c.abs_diff(p) < self.timing.disambiguation)
            }),
            _ => None,
        };
        let Some(sweep_ticks) = chosen else {
            self.stats.ambiguous_sweeps += 1;
            return;
        };
        self.last_sweep[lh][axis] = Some(sweep_ticks);
        if let Some(limit) = self.timing.delta_filter {
            // the seed's rule: report only if close to the previous sweep (none: not reported)
            if previous.is_none_or(|p| p.abs_diff(sweep_ticks) >= limit) {
                self.stats.filtered_reports += 1;
                return;
            }
        }
        self.stats.reports += 1;
        out(Report {
            lighthouse: sweep.lighthouse,
            axis: sweep.axis,
            sync_ticks: sweep.sync,
            sweep_ticks,
            ootx_bit: sweep.data,
        });
    }
}
