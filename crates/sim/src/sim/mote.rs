//! One mote's side of the simulation loop: the pulses a slot throws on its photodiode (occlusion,
//! hand wobble, outliers), the real firmware fed with the edges, and the outbox its radio fills.

use crate::clock::LocalClock;
use crate::clock::MoteClock;
use crate::receiver::{Occlusion, ReceiverConfig};
use crate::station::{Schedule, SlotPlan};
use crate::trajectory::Trajectory;
use crate::truth::TruthSample;
use lighthouse_firmware::{Mote, Radio, RadioError};
use lighthouse_geometry::{FactoryCalibration, LighthousePose, image_to_angle};
use lighthouse_proto::Axis;
use lighthouse_proto::pulse::SLOT_S;
use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand::rngs::SmallRng;
use rand_distr::Distribution;

/// Most pulses one mote can see in one slot: 4 syncs, 1 laser or outlier, 1 spurious.
pub(super) const MAX_PULSES: usize = 8;

/// Reception counters of one mote, per station and axis.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReceptionStats {
    /// Sweeps whose station had the mote in its field of view.
    pub sweeps_in_view: [[u64; 2]; 4],
    /// Of those, sweeps whose laser pulse was detected.
    pub lasers_detected: [[u64; 2]; 4],
    /// Of those, sweeps whose own sync and laser were both detected.
    pub sync_and_laser_detected: [[u64; 2]; 4],
    /// Sync pulses flashed / detected, per station.
    pub syncs_flashed: [u64; 4],
    /// Sync pulses detected, per station.
    pub syncs_detected: [u64; 4],
    /// Outlier and spurious pulses injected.
    pub outliers_injected: u64,
    /// Slots skipped because the mote was out of every station's reach.
    pub slots_out_of_reach: u64,
    /// Edges fed to the firmware.
    pub edges: u64,
}

/// What the simulation knows about one mote (for tests, `eval` and the CLI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoteInfo {
    /// Index in the scenario (groups expanded in order).
    pub index: usize,
    /// EUI-64.
    pub address: u64,
    /// The clock (true rate, drift, offset).
    pub clock: MoteClock,
    /// The face normal, unit vector in the world frame.
    pub normal_world: [f64; 3],
    /// The 802.15.4 channel it sends on.
    pub channel: u8,
    /// Index of the gateway listening to that channel.
    pub gateway: usize,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Pulse {
    pub(super) start: f64,
    pub(super) end: f64,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct OutFrame {
    pub(super) time_s: f64,
    pub(super) start: u32,
    pub(super) len: u16,
    pub(super) distance_m: f32,
}

#[derive(Debug, Default)]
pub(super) struct Outbox {
    pub(super) bytes: Vec<u8>,
    pub(super) frames: Vec<OutFrame>,
}

impl Outbox {
    pub(super) fn clear(&mut self) {
        self.bytes.clear();
        self.frames.clear();
    }
}

/// The firmware's radio: keeps every PSDU with its transmit time.
pub(super) struct OutboxRadio<'a> {
    pub(super) outbox: &'a mut Outbox,
    pub(super) now_s: f64,
    pub(super) distance_m: f32,
}

impl Radio for OutboxRadio<'_> {
    fn transmit(&mut self, psdu: &[u8]) -> core::result::Result<(), RadioError> {
        let start = self.outbox.bytes.len();
        let (Ok(start), Ok(len)) = (u32::try_from(start), u16::try_from(psdu.len())) else {
            return Err(RadioError::Failed);
        };
        self.outbox.bytes.extend_from_slice(psdu);
        self.outbox.frames.push(OutFrame {
            time_s: self.now_s,
            start,
            len,
            distance_m: self.distance_m,
        });
        Ok(())
    }
}

#[derive(Debug, Clone)]
pub(super) struct StationRt {
    pub(super) pose: LighthousePose,
    pub(super) center: Vector3<f64>,
    pub(super) ootx_bits: Vec<bool>,
    /// The factory calibration the station transmits (float16-rounded), `None` when zero.
    pub(super) calibration: Option<FactoryCalibration>,
}

pub(super) struct MoteRt {
    pub(super) info: MoteInfo,
    pub(super) normal: Vector3<f64>,
    /// The nominal normal and two unit vectors across it (the axes of the wobble).
    pub(super) normal0: Vector3<f64>,
    pub(super) wobble_axes: [Vector3<f64>; 2],
    /// Hand wobble: standard deviation (rad) and the current tilt about each axis.
    pub(super) wobble_rad: f64,
    pub(super) tilt: [f64; 2],
    pub(super) firmware: Mote,
    pub(super) trajectory: Trajectory,
    pub(super) rng: SmallRng,
    pub(super) occlusions: Vec<Occlusion>,
    pub(super) occ_until_s: f64,
    pub(super) occ_next_s: f64,
    pub(super) occ_mask: u8,
    pub(super) outbox: Outbox,
    pub(super) truth: Vec<TruthSample>,
    pub(super) stats: ReceptionStats,
    pub(super) last_gateway_distance_m: f32,
    /// The clock as a quadratic around a recent time, and until when it is good.
    pub(super) local_clock: (f64, LocalClock),
    pub(super) local_clock_until_s: f64,
    /// When in the slot the firmware's timer fires next, and its period, seconds.
    pub(super) poll_phase_s: f64,
    pub(super) poll_period_s: f64,
    /// The photodiode's edges (true time, rising), kept only when asked for
    /// ([`super::Simulation::record_edges`]).
    pub(super) edge_tap: Option<Vec<(f64, bool)>>,
}

/// Read-only per-run context shared by all motes.
pub(super) struct Ctx<'a> {
    pub(super) schedule: Schedule,
    pub(super) stations: &'a [StationRt],
    pub(super) receiver: &'a ReceiverConfig,
    pub(super) tan_fov: f64,
    pub(super) cutoff_m: f64,
    pub(super) record_truth: bool,
    pub(super) gateway_center: Vector3<f64>,
}

/// `atan(u) + pi/2` to within 0.004 rad (Rajan et al., "Efficient approximations for the
/// arctangent function", 2006: `atan(x) ~ x (pi/4 + 0.273 (1 - |x|))` on [-1, 1]).
#[inline]
pub(super) fn approx_image_to_angle(u: f64) -> f64 {
    use core::f64::consts::{FRAC_PI_2, FRAC_PI_4};
    let a = u.abs();
    let atan = if a <= 1.0 {
        a * (FRAC_PI_4 + 0.273 * (1.0 - a))
    } else {
        let r = 1.0 / a;
        FRAC_PI_2 - r * (FRAC_PI_4 + 0.273 * (1.0 - r))
    };
    FRAC_PI_2 + atan.copysign(u)
}

pub(super) fn ctx_end_s(slot: u64) -> f64 {
    slot as f64 * SLOT_S
}

pub(super) fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A laser-width pulse at a uniformly random angle of the sweep (within `half` of boresight)
/// that starts at `t_sync`: an outlier or a spurious reflection.
pub(super) fn random_sweep_pulse(
    rng: &mut SmallRng,
    t_sync: f64,
    half: f64,
    width_s: f64,
) -> Pulse {
    let a =
        rng.random_range(core::f64::consts::FRAC_PI_2 - half..core::f64::consts::FRAC_PI_2 + half);
    let start = t_sync + Schedule::sweep_delay_s(a);
    Pulse {
        start,
        end: start + width_s,
    }
}

pub(super) fn exp_draw(rng: &mut SmallRng, mean: f64) -> f64 {
    let u: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    -u.ln() * mean
}

/// The firmware's timer armed for its random transmit delay (`Mote::tx_due_tick`): a frame due
/// at or before `t_s` leaves at its own due tick (converted back to seconds with the local rate).
fn poll_due_frames(firmware: &mut Mote, radio: &mut OutboxRadio<'_>, clock: &LocalClock, t_s: f64) {
    let now = clock.ticks(t_s);
    while let Some(due) = firmware.tx_due_tick() {
        let late = now.wrapping_sub(due);
        if late >= 1 << 31 {
            return; // not due yet
        }
        radio.now_s = t_s - late as f64 / clock.rate_hz(t_s);
        firmware.poll(due, radio);
        if firmware.tx_due_tick() == Some(due) {
            return;
        }
    }
}

impl MoteRt {
    pub(super) fn occlusion_mask(
        &mut self,
        t: f64,
        receiver: &ReceiverConfig,
        stations: usize,
    ) -> u8 {
        if t >= self.occ_until_s && t >= self.occ_next_s && receiver.occlusion_rate_per_s > 0.0 {
            self.occ_until_s = t + exp_draw(&mut self.rng, receiver.occlusion_mean_s);
            self.occ_next_s =
                self.occ_until_s + exp_draw(&mut self.rng, 1.0 / receiver.occlusion_rate_per_s);
            // half of them hide everything (a hand over the mote), half one station (a body)
            self.occ_mask = if self.rng.random::<bool>() {
                0xFF
            } else {
                1 << self.rng.random_range(0..stations)
            };
        }
        let mut mask = if t < self.occ_until_s {
            self.occ_mask
        } else {
            0
        };
        for o in &self.occlusions {
            if t >= o.from_s && t < o.to_s {
                if o.stations.is_empty() {
                    mask = 0xFF;
                } else {
                    for &k in &o.stations {
                        mask |= 1 << (k & 7);
                    }
                }
            }
        }
        mask
    }

    /// Turns the face by the hand's wobble: each tilt angle is an Ornstein-Uhlenbeck process
    /// (time constant 1 s, stationary standard deviation `wobble_rad`), stepped by `dt_s`.
    pub(super) fn wobble(&mut self, dt_s: f64) {
        let decay = (-dt_s).exp();
        let kick = self.wobble_rad * (1.0 - decay * decay).sqrt();
        for t in &mut self.tilt {
            let z: f64 = rand_distr::StandardNormal.sample(&mut self.rng);
            *t = *t * decay + kick * z;
        }
        let n = self.normal0
            + self.wobble_axes[0] * self.tilt[0].tan()
            + self.wobble_axes[1] * self.tilt[1].tan();
        self.normal = n.normalize();
    }

    /// Runs one slot: the edges, then the firmware's timer tick just before the slot ends (it
    /// closes the slot's sweeps and sends batches that are old enough).
    pub(super) fn run_slot(&mut self, slot: u64, ctx: &Ctx<'_>) {
        let t0 = ctx.schedule.slot_start_s(slot);
        if t0 + SLOT_S > self.local_clock_until_s || t0 < self.local_clock.0 {
            let valid = LocalClock::valid_for_s(&self.info.clock);
            self.local_clock = (t0, LocalClock::around(&self.info.clock, t0));
            self.local_clock_until_s = t0 + valid;
        }
        let clock = self.local_clock.1;
        let (mut pulses, count) = self.slot_pulses(slot, ctx, &clock);
        // the firmware's timer: once per slot of its own (nominal) clock, at a phase that drifts
        // through the slot as the true rate differs from the assumed one
        let poll_s = t0 + self.poll_phase_s;
        self.poll_phase_s = (self.poll_phase_s + self.poll_period_s - SLOT_S).rem_euclid(SLOT_S);
        let mut polled = false;
        let mut radio = OutboxRadio {
            outbox: &mut self.outbox,
            now_s: t0,
            distance_m: self.last_gateway_distance_m,
        };
        // the photodiode sees the union of the light: sort, merge overlaps, emit edges
        let pulses = &mut pulses[..count];
        pulses.sort_unstable_by(|a, b| a.start.total_cmp(&b.start));
        let mut i = 0;
        while i < pulses.len() {
            let start = pulses[i].start;
            let mut end = pulses[i].end;
            i += 1;
            while i < pulses.len() && pulses[i].start <= end {
                end = end.max(pulses[i].end);
                i += 1;
            }
            if !polled && poll_s < start {
                poll_due_frames(&mut self.firmware, &mut radio, &clock, poll_s);
                radio.now_s = poll_s;
                self.firmware.poll(clock.ticks(poll_s), &mut radio);
                polled = true;
            }
            poll_due_frames(&mut self.firmware, &mut radio, &clock, start);
            radio.now_s = start;
            self.firmware.on_edge(clock.ticks(start), true, &mut radio);
            if let Some(tap) = &mut self.edge_tap {
                tap.push((start, true));
            }
            if !polled && poll_s < end {
                // a timer tick while the light is on: the firmware defers its timeout work to
                // the pulse's own rising edge
                poll_due_frames(&mut self.firmware, &mut radio, &clock, poll_s);
                radio.now_s = poll_s;
                self.firmware.poll(clock.ticks(poll_s), &mut radio);
                polled = true;
            }
            poll_due_frames(&mut self.firmware, &mut radio, &clock, end);
            radio.now_s = end;
            self.firmware.on_edge(clock.ticks(end), false, &mut radio);
            if let Some(tap) = &mut self.edge_tap {
                tap.push((end, false));
            }
            self.stats.edges += 2;
        }
        if !polled {
            poll_due_frames(&mut self.firmware, &mut radio, &clock, poll_s);
            radio.now_s = poll_s;
            self.firmware.poll(clock.ticks(poll_s), &mut radio);
        }
        // frames due before the slot ends leave in it (the channel is run slot by slot)
        poll_due_frames(
            &mut self.firmware,
            &mut radio,
            &clock,
            ctx.schedule.slot_start_s(slot + 1),
        );
    }

    /// Draws the pulses this mote's photodiode sees in one slot (unsorted).
    pub(super) fn slot_pulses(
        &mut self,
        slot: u64,
        ctx: &Ctx<'_>,
        clock: &LocalClock,
    ) -> ([Pulse; MAX_PULSES], usize) {
        let t0 = ctx.schedule.slot_start_s(slot);
        let plan: SlotPlan = ctx.schedule.plan(slot);
        let n = ctx.stations.len();
        let p0 = self.trajectory.position(t0).coords;
        if self.wobble_rad > 0.0 {
            self.wobble(ctx.schedule.slot_start_s(slot + 1) - t0);
        }

        let mut dist = [0.0f64; 4];
        let mut cos_inc = [0.0f64; 4];
        let mut nearest = f64::INFINITY;
        for (k, st) in ctx.stations.iter().enumerate() {
            let d = st.center - p0;
            let norm = d.norm();
            dist[k] = norm;
            cos_inc[k] = if norm > 0.0 {
                self.normal.dot(&d) / norm
            } else {
                0.0
            };
            nearest = nearest.min(norm);
        }
        let mut pulses = [Pulse {
            start: 0.0,
            end: 0.0,
        }; MAX_PULSES];
        let mut count = 0usize;
        if nearest > ctx.cutoff_m {
            self.stats.slots_out_of_reach += 1;
            return (pulses, count);
        }
        let occluded = self.occlusion_mask(t0, ctx.receiver, n);
        let rx = ctx.receiver;

        let mut sweeper_sync_start = None;
        for (k, st) in ctx.stations.iter().enumerate() {
            let t_sync = t0 + ctx.schedule.sync_offset_s(k);
            let data = st
                .ootx_bits
                .get((slot % st.ootx_bits.len().max(1) as u64) as usize)
                .copied()
                .unwrap_or(false);
            let bits = ctx.schedule.sync_bits(slot, k, data);
            let len_s = bits.length_48mhz() as f64 / 48.0e6;
            self.stats.syncs_flashed[k] += 1;
            let in_front = st.pose.to_lighthouse(&Point3::from(p0)).0.z > 0.0;
            let seen = in_front
                && occluded & (1 << k) == 0
                && self.rng.random::<f64>() < rx.sync_prob(dist[k], cos_inc[k]);
            if seen {
                let start = t_sync + rx.draw_jitter_s(&mut self.rng);
                let end = start + len_s + rx.draw_width_jitter_s(&mut self.rng);
                pulses[count] = Pulse { start, end };
                count += 1;
                self.stats.syncs_detected[k] += 1;
                if k == plan.sweeper {
                    sweeper_sync_start = Some(start);
                }
            }
        }

        // the sweep: where the rotor plane meets the (moving) mote
        let j = plan.sweeper;
        let st = &ctx.stations[j];
        let t_sync_j = t0 + ctx.schedule.sync_offset_s(j);
        let axis_i = plan.axis.index();
        let mut hit = None;
        let mut p = p0;
        let mut image = [0.0; 2];
        for iteration in 0..2 {
            let lp = st.pose.to_lighthouse(&Point3::from(p)).0;
            if lp.z <= 0.0 {
                hit = None;
                break;
            }
            let (x, y) = (lp.x / lp.z, lp.y / lp.z);
            if x.abs() > ctx.tan_fov || y.abs() > ctx.tan_fov {
                hit = None;
                break;
            }
            image = [x, y];
            let u = if plan.axis == Axis::Azimuth { x } else { y };
            // the first pass only finds when the rotor gets there (to ~10 us: the mote moves
            // micrometres); the second, exact one at that time gives the angle
            let angle = if iteration == 0 {
                approx_image_to_angle(u)
            } else {
                image_to_angle(u)
            };
            let t_hit = t_sync_j + Schedule::sweep_delay_s(angle);
            hit = Some((angle, t_hit));
            p = self.trajectory.position(t_hit).coords;
        }
        if let Some((angle, t_hit)) = hit {
            // The station's factory calibration: its laser plane reaches the mote when the rotor
            // is at the distorted angle, so the pulse comes (distorted - ideal) / omega later
            // (~0.1 ms; the mote moves micrometres meanwhile). Truth keeps the ideal geometry.
            let t_laser = match &st.calibration {
                Some(c) => {
                    let ideal = [image_to_angle(image[0]), image_to_angle(image[1])];
                    t_hit + Schedule::sweep_delay_s(c.distort_axis(plan.axis, ideal) - angle)
                }
                None => t_hit,
            };
            self.stats.sweeps_in_view[j][axis_i] += 1;
            let d_vec = st.center - p;
            let d = d_vec.norm();
            let cos = if d > 0.0 {
                self.normal.dot(&d_vec) / d
            } else {
                0.0
            };
            let mut laser_seen =
                occluded & (1 << j) == 0 && self.rng.random::<f64>() < rx.laser_prob(d, cos);
            let half = ctx.tan_fov.atan();
            let outlier = rx.outlier_prob > 0.0 && self.rng.random::<f64>() < rx.outlier_prob;
            let spurious = rx.spurious_prob > 0.0 && self.rng.random::<f64>() < rx.spurious_prob;
            let mut laser_start = t_laser;
            if outlier {
                // the direct hit is lost; a pulse at a random time of the sweep takes its place
                laser_seen = false;
                pulses[count] =
                    random_sweep_pulse(&mut self.rng, t_sync_j, half, rx.laser_width_s(d));
                count += 1;
                self.stats.outliers_injected += 1;
            }
            if laser_seen {
                laser_start =
                    t_laser + rx.draw_jitter_s(&mut self.rng) + rx.draw_hit_noise_s(&mut self.rng);
                let end = laser_start + rx.laser_width_s(d) + rx.draw_width_jitter_s(&mut self.rng);
                pulses[count] = Pulse {
                    start: laser_start,
                    end,
                };
                count += 1;
                self.stats.lasers_detected[j][axis_i] += 1;
                if sweeper_sync_start.is_some() {
                    self.stats.sync_and_laser_detected[j][axis_i] += 1;
                }
            }
            if spurious {
                pulses[count] =
                    random_sweep_pulse(&mut self.rng, t_sync_j, half, rx.laser_width_s(d));
                count += 1;
                self.stats.outliers_injected += 1;
            }
            let outlier = outlier || spurious;
            if ctx.record_truth {
                let sync_start = sweeper_sync_start.unwrap_or(t_sync_j);
                let incidence_deg = cos.clamp(-1.0, 1.0).acos().to_degrees();
                self.truth.push(TruthSample {
                    time_s: t_hit,
                    mote: self.info.index as u32,
                    address: self.info.address,
                    lighthouse: j as u8,
                    axis: plan.axis,
                    angle_rad: angle,
                    position_m: [p.x, p.y, p.z],
                    clock_hz: clock.rate_hz(t_hit),
                    sync_tick: clock.ticks(sync_start),
                    laser_tick: clock.ticks(laser_start),
                    sync_detected: sweeper_sync_start.is_some(),
                    laser_detected: laser_seen,
                    outlier_injected: outlier,
                    distance_m: d,
                    incidence_deg,
                });
            }
        }
        self.last_gateway_distance_m = (ctx.gateway_center - p).norm() as f32;
        (pulses, count)
    }
}
