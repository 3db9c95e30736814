//! Admission of new motes: an address the table does not know is a candidate, held in a
//! fixed-size set-associative table (O(1) per report whatever the flood, no Zenoh resources),
//! until its reports show the lighthouses' 120 Hz cadence; then, if its gateway's token bucket
//! allows, it is admitted and its buffered reports are replayed into its tracker.
//!
//! The rule (`docs/config.md`, "Admission"): per stream (lighthouse and axis), the tick times
//! of successive reports of a genuine mote are whole multiples of one sweep period apart
//! (FACTS.md section 2: one sweep every 1/120 s; a stream is swept every 4 periods). A report
//! 1..=`MAX_SLOTS` periods after the candidate's previous report of the same stream, within
//! `GRID_TOLERANCE` of a whole multiple of the period, is *consistent*. The period is learnt
//! from the candidate's first consistent step of at most `FIRST_MAX_SLOTS` periods (its whole
//! number of periods read at the nominal rate `tracking.tick_hz`, so the rule takes motes whose
//! real rate is within `NOMINAL_TOLERANCE` of it). A step back, a zero step or a step off the
//! grid starts the count over; a longer step (missed reports) is neutral. The reports stay
//! held (at most `CANDIDATE_REPORTS`); `needed` consistent steps without a reset admit it.
//! Random tick values pass one step with a probability of about 2e-4 (the step must fall
//! within `MAX_SLOTS` periods of a u32 counter and within 1% of the grid), so three steps in a
//! row do not happen by chance; a forger who knows the protocol still passes, and is then
//! bounded by the admission rate.
use lighthouse_proto::Axis;
use lighthouse_track::MAX_LIGHTHOUSES;

use crate::MoteId;

/// Ways per set of the candidate table.
const WAYS: usize = 4;

/// The longest step between two consistent reports of one stream, in sweep periods (133 ms:
/// a stream is swept every 4 periods, this tolerates 3 missed reports).
pub const MAX_SLOTS: u32 = 16;

/// How far the motes' real tick rate may be from `tracking.tick_hz` for the first step's whole
/// number of periods to be read right: 10%, the clock estimator's own prior (the seed's motes
/// run 8.2% off their nominal 10 MHz). Below 1 / (2 x `FIRST_MAX_SLOTS` + 1), so the reading is
/// unambiguous.
pub const NOMINAL_TOLERANCE: f64 = 0.10;

/// The longest step the period is learnt from, in periods (one stream is swept every 4).
pub const FIRST_MAX_SLOTS: u32 = 4;

/// Relative tolerance of a step against a whole multiple of the period (1% of 8.3 ms = 83 us:
/// far above the receiver's +-5 us jitter, far below a period).
pub const GRID_TOLERANCE: f64 = 0.01;

/// Reports a candidate keeps for replay on admission.
pub const CANDIDATE_REPORTS: usize = 8;

/// A candidate not heard from for this long may be replaced by any new address, ns.
const STALE_NS: u64 = 1_000_000_000;

/// One report held for replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct HeldReport {
    pub lighthouse: u8,
    pub axis: Axis,
    pub sync_ticks: u32,
    pub sweep_ticks: u32,
    pub host_ns: u64,
}

const EMPTY_REPORT: HeldReport = HeldReport {
    lighthouse: 0,
    axis: Axis::Azimuth,
    sync_ticks: 0,
    sweep_ticks: 0,
    host_ns: 0,
};

#[derive(Debug, Clone, Copy)]
struct Slot {
    id: Option<MoteId>,
    last_ns: u64,
    /// Latest tick per stream (lighthouse x 2 + axis); `None` = none yet.
    last_sync: [Option<u32>; 2 * MAX_LIGHTHOUSES],
    /// Ticks per sweep period learnt from the first consistent step (0 = not yet).
    period: f64,
    consistent: u32,
    reports: [HeldReport; CANDIDATE_REPORTS],
    len: usize,
}

/// The stream index of a report (lighthouse x 2 + axis).
fn stream(r: &HeldReport) -> usize {
    (usize::from(r.lighthouse) % MAX_LIGHTHOUSES) * 2 + r.axis.index()
}

const EMPTY_SLOT: Slot = Slot {
    id: None,
    last_ns: 0,
    last_sync: [None; 2 * MAX_LIGHTHOUSES],
    period: 0.0,
    consistent: 0,
    reports: [EMPTY_REPORT; CANDIDATE_REPORTS],
    len: 0,
};

impl Slot {
    fn start(&mut self, id: MoteId, report: HeldReport) {
        *self = EMPTY_SLOT;
        self.id = Some(id);
        self.last_ns = report.host_ns;
        self.last_sync[stream(&report)] = Some(report.sync_ticks);
        self.hold(report);
    }

    fn hold(&mut self, report: HeldReport) {
        if self.len == CANDIDATE_REPORTS {
            self.reports.copy_within(1.., 0);
            self.len -= 1;
        }
        self.reports[self.len] = report;
        self.len += 1;
    }
}

/// A token bucket: `rate` tokens per second up to `burst`, refilled by host time.
#[derive(Debug, Clone, Copy)]
struct Bucket {
    tokens: f64,
    last_ns: u64,
}

/// Counters of the admission.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct AdmissionCounters {
    /// Reports of addresses not in the table offered to the candidates.
    pub offered: u64,
    /// Inconsistent steps (the candidate's count started over).
    pub discarded: u64,
    /// Candidates replaced by a new address (their set was full).
    pub replaced: u64,
    /// Reports of new addresses not held because their set was full of fresh, consistent
    /// candidates.
    pub no_slot: u64,
    /// Admissions deferred because the gateway's admission rate was used up.
    pub throttled: u64,
    /// Candidates admitted.
    pub admitted: u64,
}

/// What [`Candidates::offer`] decided.
#[derive(Debug, PartialEq)]
pub(crate) enum Offer {
    /// Held; not (yet) admitted.
    Held,
    /// Admitted: these reports (oldest first, the offered one last) go to the new mote.
    Admit(Vec<HeldReport>),
}

/// The candidate table and the per-gateway admission buckets.
pub(crate) struct Candidates {
    slots: Vec<Slot>,
    sets: usize,
    nominal_period: f64,
    needed: u32,
    rate_per_ns: f64,
    burst: f64,
    buckets: Vec<Bucket>,
    pub counters: AdmissionCounters,
}

impl Candidates {
    /// `slots` candidates (rounded up to whole sets of 4), admitted after `needed` consistent
    /// steps (0: on the first report) at `rate_per_s` (bursts of `burst`) per gateway;
    /// `tick_hz` is the motes' nominal tick rate.
    pub(crate) fn new(
        slots: usize,
        needed: u32,
        rate_per_s: f64,
        burst: u32,
        tick_hz: f64,
    ) -> Candidates {
        let sets = slots.div_ceil(WAYS).max(1);
        Candidates {
            slots: vec![EMPTY_SLOT; sets * WAYS],
            sets,
            nominal_period: tick_hz / 120.0,
            needed,
            rate_per_ns: rate_per_s / 1e9,
            burst: f64::from(burst.max(1)),
            buckets: Vec::new(),
            counters: AdmissionCounters::default(),
        }
    }

    fn set_of(&self, id: MoteId) -> usize {
        // Fibonacci hashing of the address: a forger cannot aim at a set without knowing the
        // table size, and nearby addresses spread.
        let raw = match id {
            MoteId::Extended(a) => a ^ 0x9e37_79b9_7f4a_7c15,
            MoteId::Short(a) => u64::from(a) ^ 0x5bd1_e995,
        };
        let h = raw.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        ((h >> 32) as usize) % self.sets
    }

    /// Takes one report of `id` (not in the mote table), read from `gateway`.
    pub(crate) fn offer(&mut self, gateway: u16, id: MoteId, report: HeldReport) -> Offer {
        self.counters.offered += 1;
        let now = report.host_ns;
        let base = self.set_of(id) * WAYS;
        let set = &mut self.slots[base..base + WAYS];
        let k = match set.iter().position(|s| s.id == Some(id)) {
            Some(k) => k,
            None => {
                // An empty way, else the weakest: a stale one, else the one without a
                // consistent step with the fewest reports, oldest first. Fresh consistent
                // candidates (genuine motes joining) are never pushed out by a flood of
                // one-report addresses, and one with two reports only by a stale one.
                let pick = set.iter().position(|s| s.id.is_none()).or_else(|| {
                    set.iter()
                        .enumerate()
                        .filter(|(_, s)| {
                            s.consistent == 0 || now.saturating_sub(s.last_ns) > STALE_NS
                        })
                        .min_by_key(|(_, s)| (s.consistent, s.len, s.last_ns))
                        .map(|(k, _)| k)
                });
                let Some(k) = pick else {
                    self.counters.no_slot += 1;
                    return Offer::Held;
                };
                if set[k].id.is_some() {
                    self.counters.replaced += 1;
                }
                set[k].start(id, report);
                return if self.needed == 0 {
                    // no evidence needed: straight to the rate limit
                    self.admit(gateway, base + k)
                } else {
                    Offer::Held
                };
            }
        };
        let slot = &mut set[k];
        let stream = stream(&report);
        slot.last_ns = now;
        let previous = slot.last_sync[stream].replace(report.sync_ticks);
        slot.hold(report);
        if let Some(prev) = previous {
            let step = f64::from(lighthouse_track::clock::signed_step(
                prev,
                report.sync_ticks,
            ));
            let nominal = self.nominal_period;
            let (period, tolerance) = if slot.period > 0.0 {
                (slot.period, GRID_TOLERANCE)
            } else {
                (nominal, NOMINAL_TOLERANCE)
            };
            let k = (step / period).round();
            let longest = if slot.period > 0.0 {
                MAX_SLOTS
            } else {
                FIRST_MAX_SLOTS
            };
            if step > (f64::from(longest) + 0.5) * period {
                // a gap (missed reports), or too long to learn the period from: neither for
                // nor against
            } else if step > 0.0 && k >= 1.0 && (step - k * period).abs() <= tolerance * k * period
            {
                slot.consistent += 1;
                if slot.period == 0.0 {
                    slot.period = step / k;
                }
            } else {
                // Off the grid, zero or back: the count starts over from this report; what is
                // held stays held (on admission the tracked mote's own tick checks sort it).
                self.counters.discarded += 1;
                slot.consistent = 0;
                slot.period = 0.0;
                return Offer::Held;
            }
        }
        if slot.consistent < self.needed {
            return Offer::Held;
        }
        self.admit(gateway, base + k)
    }

    /// Admits the candidate in slot `index` if its gateway's bucket has a token.
    fn admit(&mut self, gateway: u16, index: usize) -> Offer {
        let slot = &mut self.slots[index];
        let now = slot.last_ns;
        let g = usize::from(gateway);
        if self.buckets.len() <= g {
            self.buckets.resize(
                g + 1,
                Bucket {
                    tokens: self.burst,
                    last_ns: now,
                },
            );
        }
        let b = &mut self.buckets[g];
        b.tokens =
            (b.tokens + now.saturating_sub(b.last_ns) as f64 * self.rate_per_ns).min(self.burst);
        b.last_ns = b.last_ns.max(now);
        if b.tokens < 1.0 {
            self.counters.throttled += 1;
            return Offer::Held;
        }
        b.tokens -= 1.0;
        self.counters.admitted += 1;
        let held = slot.reports[..slot.len].to_vec();
        *slot = EMPTY_SLOT;
        Offer::Admit(held)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HZ: f64 = 10.82e6;
    const P: f64 = HZ / 120.0;

    fn report(lighthouse: u8, sync: f64, host_ns: u64) -> HeldReport {
        HeldReport {
            lighthouse,
            axis: Axis::Azimuth,
            sync_ticks: sync as u32,
            sweep_ticks: 40_000,
            host_ns,
        }
    }

    /// A genuine mote's reports: the azimuth streams of lighthouses A and B alternating every
    /// period (each stream every 2 periods), at `rate` times the nominal tick rate.
    fn genuine(rate: f64, n: usize, start: f64) -> Vec<HeldReport> {
        (0..n)
            .map(|i| {
                let lighthouse = (i % 2) as u8;
                let sync = start + (i as f64 * P + f64::from(lighthouse) * 4_500.0) * rate;
                report(lighthouse, sync, 1_000_000 + i as u64 * 8_333_333)
            })
            .collect()
    }

    #[test]
    fn a_genuine_mote_is_admitted_after_the_needed_steps_with_its_reports() {
        for rate in [0.905, 0.924, 0.97, 1.0, 1.0005, 1.03, 1.082, 1.095] {
            let mut c = Candidates::new(64, 3, 100.0, 10, HZ);
            let id = MoteId::Extended(7);
            let reports = genuine(rate, 10, 1e6);
            let mut admitted = None;
            for (i, r) in reports.iter().enumerate() {
                if let Offer::Admit(held) = c.offer(0, id, *r) {
                    admitted = Some((i, held));
                    break;
                }
            }
            // Reports 0 and 1 open lighthouses A and B; 2, 3, 4 are the three steps.
            let (i, held) = admitted.unwrap_or_else(|| panic!("rate {rate}: not admitted"));
            assert_eq!(i, 4, "rate {rate}");
            assert_eq!(held, reports[..5].to_vec());
            assert_eq!(c.counters.admitted, 1);
        }
    }

    #[test]
    fn random_ticks_are_never_admitted() {
        let mut c = Candidates::new(1024, 3, 1e6, 1_000_000, HZ);
        let mut x = 0x1234_5678_9abc_def0u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        // 200 k reports over 100 addresses (2000 each): a flood that repeats addresses.
        for i in 0..200_000u64 {
            let id = MoteId::Extended(next() % 100);
            let r = report((next() % 2) as u8, (next() as u32) as f64, i * 1000);
            assert_eq!(c.offer(0, id, r), Offer::Held);
        }
        assert_eq!(c.counters.admitted, 0);
        // About half the steps go back (the count starts over); nearly all others are gaps.
        assert!(c.counters.discarded > 90_000, "{:?}", c.counters);
    }

    #[test]
    fn a_replayed_or_off_grid_tick_starts_the_count_over() {
        let mut c = Candidates::new(64, 3, 100.0, 10, HZ);
        let id = MoteId::Short(3);
        let r = genuine(1.0, 4, 5e6);
        for x in &r[..3] {
            assert_eq!(c.offer(0, id, *x), Offer::Held);
        }
        // The same report again: a zero step.
        assert_eq!(c.offer(0, id, r[2]), Offer::Held);
        assert_eq!(c.counters.discarded, 1);
        // Half a period off the grid.
        let mut off = r[3];
        off.sync_ticks = off.sync_ticks.wrapping_add((P / 2.0) as u32);
        assert_eq!(c.offer(0, id, off), Offer::Held);
        assert_eq!(c.counters.discarded, 2);
        // Three consistent steps after it admit, with the reports held since the start (the
        // last `CANDIDATE_REPORTS`).
        let mut admitted = None;
        for k in 1..=3u32 {
            for l in 0..2u8 {
                let mut next = off;
                next.lighthouse = l;
                let from = if l == 0 {
                    r[2].sync_ticks
                } else {
                    off.sync_ticks
                };
                next.sync_ticks = from.wrapping_add((f64::from(k) * 2.0 * P) as u32);
                if let Offer::Admit(held) = c.offer(0, id, next) {
                    admitted.get_or_insert(held);
                }
            }
        }
        let held = admitted.expect("admitted");
        assert_eq!(held.len(), CANDIDATE_REPORTS);
        assert_eq!(c.counters.admitted, 1);
    }

    #[test]
    fn the_admission_rate_is_bounded_per_gateway() {
        // 1 per second with bursts of 2: 50 genuine candidates on gateway 0 ready at once,
        // only 2 admitted at once, one more a second later; gateway 1 has its own bucket.
        let mut c = Candidates::new(256, 1, 1.0, 2, HZ);
        let mut admitted = [0; 2];
        for gateway in 0..2u16 {
            for m in 0..50u64 {
                let id = MoteId::Extended(u64::from(gateway) * 1000 + m);
                for r in genuine(1.0, 3, 1e6) {
                    if let Offer::Admit(_) = c.offer(gateway, id, r) {
                        admitted[usize::from(gateway)] += 1;
                    }
                }
            }
        }
        assert_eq!(admitted, [2, 2]);
        assert!(c.counters.throttled > 0);
        // A second later gateway 0's bucket holds one token: a waiting candidate's next
        // report admits it.
        let id = MoteId::Extended(10);
        let mut later = genuine(1.0, 4, 1e6)[3];
        later.host_ns += 1_000_000_000;
        assert!(matches!(c.offer(0, id, later), Offer::Admit(_)));
    }

    #[test]
    fn a_flood_of_new_addresses_does_not_push_out_a_joining_mote() {
        // 256 slots (64 sets of 4) and 50 one-report addresses between two reports of the
        // genuine mote (every 8.3 ms): per set the density of 100 k new addresses a second
        // on the default 4096 slots.
        let mut c = Candidates::new(256, 3, 100.0, 10, HZ);
        let id = MoteId::Extended(0xfeed);
        let reports = genuine(1.0, 10, 2e6);
        let mut flood = 1u64 << 40;
        let mut admitted = false;
        for r in &reports {
            for _ in 0..50 {
                flood += 1;
                let _ = c.offer(0, MoteId::Extended(flood), report(0, 1.0, r.host_ns));
            }
            if let Offer::Admit(_) = c.offer(0, id, *r) {
                admitted = true;
            }
        }
        assert!(admitted, "{:?}", c.counters);
    }
}
