//! Test-only synthesiser of lighthouse v1 pulse trains as the mote's photodiode sees them, and a
//! fake radio that records (or refuses) frames.
//!
//! Timing follows Table I of the paper and FACTS.md §2: one slot every 1/120 s; station A's sync
//! opens the slot, station B's follows 417 us later; the station that sweeps has `skip` clear;
//! slots cycle A-azimuth, A-elevation, B-azimuth, B-elevation (each angle at 30 Hz). A laser hit
//! comes `angle / (2*pi*60)` seconds after the sweeping station's sync rising edge (the seed's
//! convention, pi/2 = boresight). Sync widths are the real lengths (`3000 + 500a + 1000d + 2000s`
//! ticks of 48 MHz); ticks are counted by a clock of `true_tick_hz`, which need not be the rate
//! the mote assumes.

use crate::{Radio, RadioError};
use lighthouse_proto::Axis;
use lighthouse_proto::pulse::SyncBits;
use std::vec::Vec;

/// Offset of station B's sync after station A's (FACTS.md §2: ~417 us).
pub const PAIR_OFFSET_S: f64 = 417e-6;
/// Width of a laser hit on the photodiode.
pub const LASER_WIDTH_S: f64 = 20e-6;

/// xorshift64*: small, seeded, good enough for test noise.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [-a, a].
    pub fn sym(&mut self, a: f64) -> f64 {
        (self.unit() * 2.0 - 1.0) * a
    }
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
}

/// What to synthesise.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The rate the mote's RF timer really runs at.
    pub true_tick_hz: f64,
    /// Counter value at t = 0 (set near `u32::MAX` to cross the wrap).
    pub start_tick: u32,
    /// 1 = a single station A, 2 = A and B (3 or 4: lighthouse-sim's extension, syncs 417 us
    /// apart in station order).
    pub stations: u8,
    /// True angles in radians, `[lighthouse][axis]`.
    pub angles: [[f64; 2]; 4],
    /// Seconds the first slot starts after t = 0.
    pub first_slot_s: f64,
    /// Per-pulse latency jitter (both edges move together), uniform +- this many seconds.
    pub delay_jitter_s: f64,
    /// Per-pulse width jitter (falling edge only), uniform +-.
    pub width_jitter_s: f64,
    /// Probability that a sync pulse is not seen.
    pub miss_sync: f64,
    /// Probability that a laser hit is not seen.
    pub miss_laser: f64,
    /// Expected spurious pulses per slot (random time and width 0..150 us).
    pub spurious_per_slot: f64,
    pub seed: u64,
    /// Per station, a bit stream its syncs' data bits cycle through (a real OOTX stream, e.g.
    /// `OotxEncoder::for_info(..)` repeated), starting `.1` bits in at slot 0; a station without
    /// one sends [`ootx_bit`]'s pattern.
    pub ootx_streams: Vec<(Vec<bool>, usize)>,
}

impl Scene {
    /// The data bit station `lighthouse` sends in slot `n`.
    pub fn data_bit(&self, lighthouse: u8, n: u64) -> bool {
        match self.ootx_streams.get(lighthouse as usize) {
            Some((bits, start)) if !bits.is_empty() => {
                bits[((*start as u64 + n) % bits.len() as u64) as usize]
            }
            _ => ootx_bit(lighthouse, n),
        }
    }
}

impl Scene {
    pub fn two_stations(true_tick_hz: f64) -> Scene {
        let deg = core::f64::consts::PI / 180.0;
        Scene {
            true_tick_hz,
            start_tick: 12_345,
            stations: 2,
            angles: [
                [80.0 * deg, 97.5 * deg],
                [104.25 * deg, 71.0 * deg],
                [60.0 * deg, 120.0 * deg],
                [91.0 * deg, 89.0 * deg],
            ],
            first_slot_s: 0.0,
            delay_jitter_s: 1e-6,
            width_jitter_s: 2e-6,
            miss_sync: 0.0,
            miss_laser: 0.0,
            spurious_per_slot: 0.0,
            seed: 1,
            ootx_streams: Vec::new(),
        }
    }
}

/// One photodiode edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Edge {
    pub tick: u32,
    pub rising: bool,
}

/// What one slot really was.
#[derive(Debug, Clone, Copy)]
pub struct SlotTruth {
    pub lighthouse: u8,
    pub axis: Axis,
    /// Ideal (jitter-free) tick of the sweeping station's sync rising edge.
    pub sync_tick: u32,
    pub angle_rad: f64,
    pub ootx_bit: bool,
    /// The sweeping station's sync and the laser hit were both emitted and seen.
    pub measurable: bool,
    /// The other station's sync was lost.
    pub partner_missed: bool,
    /// A spurious pulse of about laser width (9..60 us) fell inside this slot's sweep window.
    pub spurious_laser: bool,
}

#[derive(Debug, Clone, Copy)]
struct SynthPulse {
    rise_s: f64,
    fall_s: f64,
    spurious: bool,
}

/// The OOTX bit a station sends in slot `n` (an arbitrary but known pattern).
pub fn ootx_bit(lighthouse: u8, slot: u64) -> bool {
    (slot / 3 + lighthouse as u64) % 2 == 1
}

fn sync_width_s(bits: SyncBits) -> f64 {
    bits.length_48mhz() as f64 / 48.0e6
}

/// Synthesise `slots` slots. Returns the edges in time order and the truth per slot.
pub fn synthesise(scene: &Scene, slots: u64) -> (Vec<Edge>, Vec<SlotTruth>) {
    let mut rng = Rng::new(scene.seed);
    let mut pulses: Vec<SynthPulse> = Vec::new();
    let mut truth = Vec::new();
    let slot_s = 1.0 / 120.0;
    let tick_of = |t: f64| -> u32 {
        let ticks = (t * scene.true_tick_hz).round() as i64;
        scene.start_tick.wrapping_add(ticks as u32)
    };
    for n in 0..slots {
        let t0 = scene.first_slot_s + n as f64 * slot_s;
        let axis = if n % 2 == 0 {
            Axis::Azimuth
        } else {
            Axis::Elevation
        };
        // round robin as lighthouse-sim's schedule: slot n is swept by station (n / 2) % N
        let sweeper = ((n / 2) % scene.stations.max(1) as u64) as u8;
        let mut sweeper_sync_seen = false;
        let mut partner_missed = false;
        let mut sweeper_sync_s = t0;
        for station in 0..scene.stations {
            let t = t0 + station as f64 * PAIR_OFFSET_S;
            let bits = SyncBits {
                axis,
                data: scene.data_bit(station, n),
                skip: station != sweeper,
            };
            let seen = !rng.chance(scene.miss_sync);
            if station == sweeper {
                sweeper_sync_seen = seen;
                sweeper_sync_s = t;
            } else {
                partner_missed = !seen;
            }
            let delay = rng.sym(scene.delay_jitter_s);
            let width = sync_width_s(bits) + rng.sym(scene.width_jitter_s);
            if seen {
                pulses.push(SynthPulse {
                    rise_s: t + delay,
                    fall_s: t + delay + width,
                    spurious: false,
                });
            }
        }
        let angle = scene.angles[sweeper as usize][axis.index()];
        let t_laser = sweeper_sync_s + angle / (core::f64::consts::TAU * 60.0);
        let laser_seen = !rng.chance(scene.miss_laser);
        let delay = rng.sym(scene.delay_jitter_s);
        let width = LASER_WIDTH_S + rng.sym(scene.width_jitter_s);
        if laser_seen {
            pulses.push(SynthPulse {
                rise_s: t_laser + delay,
                fall_s: t_laser + delay + width,
                spurious: false,
            });
        }
        truth.push(SlotTruth {
            lighthouse: sweeper,
            axis,
            sync_tick: tick_of(sweeper_sync_s),
            angle_rad: angle,
            ootx_bit: scene.data_bit(sweeper, n),
            measurable: sweeper_sync_seen && laser_seen,
            partner_missed,
            spurious_laser: false,
        });
        // spurious pulses: Poisson-ish count, uniform time in the slot, width 0..150 us
        let mut expected = scene.spurious_per_slot;
        while expected > 0.0 {
            if rng.chance(expected.min(1.0)) {
                let t = t0 + rng.unit() * slot_s;
                let w = rng.unit() * 150e-6;
                let in_sweep = t - sweeper_sync_s;
                if (9e-6..60e-6).contains(&w)
                    && (600e-6..slot_s - 600e-6).contains(&in_sweep)
                    && let Some(last) = truth.last_mut()
                {
                    last.spurious_laser = true;
                }
                pulses.push(SynthPulse {
                    rise_s: t,
                    fall_s: t + w,
                    spurious: true,
                });
            }
            expected -= 1.0;
        }
    }
    pulses.sort_by(|a, b| a.rise_s.total_cmp(&b.rise_s));
    // a spurious pulse that overlaps a real one would merge with it on a real receiver; keep the
    // synthesised train to non-overlapping pulses (5 us guard)
    let mut kept: Vec<SynthPulse> = Vec::with_capacity(pulses.len());
    for p in pulses {
        if let Some(last) = kept.last().copied()
            && p.rise_s < last.fall_s + 5e-6
        {
            if p.spurious {
                continue;
            }
            if last.spurious {
                kept.pop();
            }
        }
        kept.push(p);
    }
    let mut edges = Vec::with_capacity(kept.len() * 2);
    for p in kept {
        edges.push(Edge {
            tick: tick_of(p.rise_s),
            rising: true,
        });
        edges.push(Edge {
            tick: tick_of(p.fall_s),
            rising: false,
        });
    }
    (edges, truth)
}

/// A radio that keeps every PSDU it is given, and can be told to fail.
#[derive(Debug, Default)]
pub struct FakeRadio {
    pub frames: Vec<Vec<u8>>,
    /// Refuse every `fail_every`-th transmit (0 = never).
    pub fail_every: u32,
    pub attempts: u32,
}

impl Radio for FakeRadio {
    fn transmit(&mut self, psdu: &[u8]) -> Result<(), RadioError> {
        self.attempts += 1;
        if self.fail_every != 0 && self.attempts.is_multiple_of(self.fail_every) {
            return Err(RadioError::Busy);
        }
        self.frames.push(psdu.to_vec());
        Ok(())
    }
}
