//! The simulation loop: slots of the stations -> photodiode edges on each mote's clock -> the real
//! `lighthouse-firmware` mote -> PSDUs -> the virtual OpenMote -> serial bytes, plus ground truth.
//!
//! Motes are independent (each has its own random stream, seeded from the scenario seed and its
//! index), so the result does not depend on how many threads run them. The hot path (one mote,
//! one slot) allocates nothing: pulses live in a fixed array, frames and truth go to buffers that
//! are reused from chunk to chunk.

use crate::clock::{LocalClock, MoteClock};
use crate::error::Result;
use crate::gateway::{GatewayStats, VirtualOpenMote};
use crate::receiver::{Occlusion, ReceiverConfig};
use crate::scenario::{GatewayConfig, RadioConfig, Scenario};
use crate::station::{Schedule, SlotPlan};
use crate::trajectory::Trajectory;
use crate::truth::TruthSample;
use lighthouse_firmware::{Mote, MoteConfig, MoteStats, Radio, RadioError};
use lighthouse_geometry::{FactoryCalibration, LighthousePose, image_to_angle};
use lighthouse_proto::Axis;
use lighthouse_proto::pulse::SLOT_S;
use nalgebra::{Point3, Vector3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::Distribution;

/// Slots per pass of [`Simulation::run_until`].
const PASS_SLOTS: u64 = 12;

/// Most pulses one mote can see in one slot: 4 syncs, 1 laser or outlier, 1 spurious.
const MAX_PULSES: usize = 8;

/// How a [`Simulation`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimOptions {
    /// Record a [`TruthSample`] for every sweep a mote could see.
    pub record_truth: bool,
    /// Worker threads for the motes (1 = run on the caller's thread).
    pub threads: usize,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            record_truth: true,
            threads: 1,
        }
    }
}

/// What one call of [`Simulation::next_chunk`] produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimChunk {
    /// Simulated time at the end of the chunk, seconds (a whole number of slots).
    pub sim_time_s: f64,
    /// Serial bytes of the (first) virtual OpenMote, in the order they leave it.
    pub gateway_bytes: Vec<u8>,
    /// Serial bytes of the other OpenMotes, one per further channel of `radio.channels`
    /// (empty with one channel): `extra_gateway_bytes[k]` is gateway `k + 1`.
    pub extra_gateway_bytes: Vec<Vec<u8>>,
    /// Ground truth of the sweeps in this chunk, in time order (empty without `record_truth`).
    pub truth: Vec<TruthSample>,
}

/// Buffers [`Simulation::run_until`] appends to (reuse them to avoid allocating).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimOutput {
    /// Serial bytes of the (first) virtual OpenMote.
    pub gateway_bytes: Vec<u8>,
    /// Serial bytes of gateways 1.. (one per further channel), created as needed.
    pub extra_gateway_bytes: Vec<Vec<u8>>,
    /// Ground truth, in time order.
    pub truth: Vec<TruthSample>,
}

impl SimOutput {
    /// Empties the buffers (keeping their capacity).
    pub fn clear(&mut self) {
        self.gateway_bytes.clear();
        for b in &mut self.extra_gateway_bytes {
            b.clear();
        }
        self.truth.clear();
    }

    /// The serial bytes of gateway `k` (0 = the first).
    pub fn gateway(&self, k: usize) -> &[u8] {
        match k {
            0 => &self.gateway_bytes,
            _ => self
                .extra_gateway_bytes
                .get(k - 1)
                .map(Vec::as_slice)
                .unwrap_or(&[]),
        }
    }

    fn serial_mut(&mut self, k: usize) -> &mut Vec<u8> {
        if k == 0 {
            return &mut self.gateway_bytes;
        }
        while self.extra_gateway_bytes.len() < k {
            self.extra_gateway_bytes.push(Vec::new());
        }
        &mut self.extra_gateway_bytes[k - 1]
    }
}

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
struct Pulse {
    start: f64,
    end: f64,
}

#[derive(Debug, Clone, Copy)]
struct OutFrame {
    time_s: f64,
    start: u32,
    len: u16,
    distance_m: f32,
}

#[derive(Debug, Default)]
struct Outbox {
    bytes: Vec<u8>,
    frames: Vec<OutFrame>,
}

impl Outbox {
    fn clear(&mut self) {
        self.bytes.clear();
        self.frames.clear();
    }
}

/// The firmware's radio: keeps every PSDU with its transmit time.
struct OutboxRadio<'a> {
    outbox: &'a mut Outbox,
    now_s: f64,
    distance_m: f32,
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
struct StationRt {
    pose: LighthousePose,
    center: Vector3<f64>,
    ootx_bits: Vec<bool>,
    /// The factory calibration the station transmits (float16-rounded), `None` when zero.
    calibration: Option<FactoryCalibration>,
}

struct MoteRt {
    info: MoteInfo,
    normal: Vector3<f64>,
    /// The nominal normal and two unit vectors across it (the axes of the wobble).
    normal0: Vector3<f64>,
    wobble_axes: [Vector3<f64>; 2],
    /// Hand wobble: standard deviation (rad) and the current tilt about each axis.
    wobble_rad: f64,
    tilt: [f64; 2],
    firmware: Mote,
    trajectory: Trajectory,
    rng: SmallRng,
    occlusions: Vec<Occlusion>,
    occ_until_s: f64,
    occ_next_s: f64,
    occ_mask: u8,
    outbox: Outbox,
    truth: Vec<TruthSample>,
    stats: ReceptionStats,
    last_gateway_distance_m: f32,
    /// The clock as a quadratic around a recent time, and until when it is good.
    local_clock: (f64, LocalClock),
    local_clock_until_s: f64,
    /// When in the slot the firmware's timer fires next, and its period, seconds.
    poll_phase_s: f64,
    poll_period_s: f64,
}

/// Read-only per-run context shared by all motes.
struct Ctx<'a> {
    schedule: Schedule,
    stations: &'a [StationRt],
    receiver: &'a ReceiverConfig,
    tan_fov: f64,
    cutoff_m: f64,
    record_truth: bool,
    gateway_center: Vector3<f64>,
}

/// `atan(u) + pi/2` to within 0.004 rad (Rajan et al., "Efficient approximations for the
/// arctangent function", 2006: `atan(x) ~ x (pi/4 + 0.273 (1 - |x|))` on [-1, 1]).
#[inline]
fn approx_image_to_angle(u: f64) -> f64 {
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

fn ctx_end_s(slot: u64) -> f64 {
    slot as f64 * SLOT_S
}

fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A laser-width pulse at a uniformly random angle of the sweep (within `half` of boresight)
/// that starts at `t_sync`: an outlier or a spurious reflection.
fn random_sweep_pulse(rng: &mut SmallRng, t_sync: f64, half: f64, width_s: f64) -> Pulse {
    let a =
        rng.random_range(core::f64::consts::FRAC_PI_2 - half..core::f64::consts::FRAC_PI_2 + half);
    let start = t_sync + Schedule::sweep_delay_s(a);
    Pulse {
        start,
        end: start + width_s,
    }
}

fn exp_draw(rng: &mut SmallRng, mean: f64) -> f64 {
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
    fn occlusion_mask(&mut self, t: f64, receiver: &ReceiverConfig, stations: usize) -> u8 {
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
    fn wobble(&mut self, dt_s: f64) {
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
    fn run_slot(&mut self, slot: u64, ctx: &Ctx<'_>) {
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
    fn slot_pulses(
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
                laser_start = t_laser + rx.draw_jitter_s(&mut self.rng);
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

/// A running simulation of one scenario.
pub struct Simulation {
    scenario: Scenario,
    schedule: Schedule,
    stations: Vec<StationRt>,
    poses: Vec<LighthousePose>,
    motes: Vec<MoteRt>,
    gateways: Vec<VirtualOpenMote>,
    options: SimOptions,
    next_slot: u64,
    order: Vec<(f64, u32, u32)>,
    gateway_center: Vector3<f64>,
}

impl core::fmt::Debug for Simulation {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Simulation")
            .field("stations", &self.stations.len())
            .field("motes", &self.motes.len())
            .field("next_slot", &self.next_slot)
            .finish_non_exhaustive()
    }
}

impl Simulation {
    /// A simulation of `scenario` under `seed` with default options (truth on, one thread).
    pub fn new(scenario: Scenario, seed: u64) -> Result<Simulation> {
        Simulation::with_options(scenario, seed, SimOptions::default())
    }

    /// A simulation with explicit options.
    pub fn with_options(scenario: Scenario, seed: u64, options: SimOptions) -> Result<Simulation> {
        scenario.validate()?;
        let schedule = Schedule::new(
            scenario.stations.len(),
            scenario.timing.sync_spacing_us * 1e-6,
        )?;
        let mut poses = Vec::new();
        let mut stations = Vec::new();
        for (i, cfg) in scenario.stations.iter().enumerate() {
            let pose = cfg.pose(i, scenario.world_up)?;
            let ootx_bits = crate::ootx::station_ootx_bits(cfg, i, &pose, scenario.world_up)?;
            let info = crate::ootx::station_info(cfg, i, &pose, scenario.world_up);
            let calibration =
                Some(crate::ootx::transmitted_calibration(&info)).filter(|c| !c.is_zero());
            stations.push(StationRt {
                pose,
                center: pose.center_world_m().coords,
                ootx_bits,
                calibration,
            });
            poses.push(pose);
        }
        let centroid =
            stations.iter().map(|s| s.center).sum::<Vector3<f64>>() / stations.len() as f64;

        let assumed_hz = scenario
            .clock
            .firmware_assumed_hz
            .unwrap_or(scenario.clock.mean_hz)
            .round() as u32;
        let channels = scenario.radio.channel_list();
        let mut motes = Vec::with_capacity(scenario.mote_count());
        let addresses = scenario.mote_addresses()?;
        for (g_index, group) in scenario.motes.iter().enumerate() {
            let mut group_rng =
                SmallRng::seed_from_u64(splitmix(seed ^ splitmix(0xA11C_E000 + g_index as u64)));
            for _ in 0..group.count {
                let index = motes.len();
                let address = addresses[index];
                let offset = if group.spread_m > 0.0 {
                    Vector3::from_fn(|_, _| {
                        group_rng.random_range(-group.spread_m..=group.spread_m)
                    })
                } else {
                    Vector3::zeros()
                };
                let mut rng = SmallRng::seed_from_u64(splitmix(seed ^ splitmix(index as u64 + 1)));
                let mut clock = MoteClock::draw(&scenario.clock, &mut rng);
                if let Some(hz) = group.clock_hz {
                    clock = MoteClock::fixed(hz, clock.ticks(0.0));
                }
                let start = Vector3::from(group.trajectory.start_m()) + offset;
                let normal = match group.normal {
                    Some(n) => Vector3::from(n).normalize(),
                    None => (centroid - start)
                        .try_normalize(1e-12)
                        .unwrap_or_else(Vector3::z),
                };
                let mut fw_config = MoteConfig::new(address, assumed_hz);
                // the firmware tells up to 4 stations apart by their sync's position in the slot
                // (1 station: its default 2, which locks on to a lone station by itself)
                fw_config.stations = stations.len().clamp(2, 4) as u8;
                fw_config.pan_id = scenario.firmware.pan_id;
                fw_config.reports_per_frame = scenario.firmware.reports_per_frame;
                fw_config.legacy_frames = scenario.firmware.legacy_frames;
                fw_config.delta_filter_us = scenario.firmware.delta_filter_us;
                if let Some(age) = scenario.firmware.max_report_age_us {
                    fw_config.max_report_age_us = age;
                }
                if let Some(delay) = scenario.firmware.tx_delay_max_us {
                    fw_config.tx_delay_max_us = delay;
                }
                let poll_phase_s = rng.random_range(0.0..SLOT_S);
                let rate = scenario.receiver.occlusion_rate_per_s;
                let occ_next_s = if rate > 0.0 {
                    exp_draw(&mut rng, 1.0 / rate)
                } else {
                    f64::INFINITY
                };
                motes.push(MoteRt {
                    info: MoteInfo {
                        channel: channels[index % channels.len()],
                        gateway: index % channels.len(),
                        index,
                        address,
                        clock,
                        normal_world: [normal.x, normal.y, normal.z],
                    },
                    normal,
                    normal0: normal,
                    wobble_axes: {
                        let helper = if normal.x.abs() < 0.9 {
                            Vector3::x()
                        } else {
                            Vector3::y()
                        };
                        let u = normal.cross(&helper).normalize();
                        [u, normal.cross(&u)]
                    },
                    wobble_rad: group.wobble_deg.to_radians(),
                    tilt: [0.0; 2],
                    firmware: Mote::new(fw_config),
                    trajectory: Trajectory::new(
                        &group.trajectory,
                        offset,
                        splitmix(seed ^ ((index as u64) << 20)),
                    ),
                    rng,
                    occlusions: group.occlusions.clone(),
                    occ_until_s: f64::NEG_INFINITY,
                    occ_next_s,
                    occ_mask: 0,
                    outbox: Outbox::default(),
                    truth: Vec::new(),
                    stats: ReceptionStats::default(),
                    last_gateway_distance_m: 1.0,
                    local_clock: (0.0, LocalClock::around(&clock, 0.0)),
                    local_clock_until_s: f64::NEG_INFINITY,
                    poll_phase_s,
                    poll_period_s: (assumed_hz / 120) as f64 / clock.base_hz(),
                });
            }
        }
        let gateways = channels
            .iter()
            .enumerate()
            .map(|(k, &channel)| {
                let rng =
                    SmallRng::seed_from_u64(splitmix(seed ^ 0x6A7E_3A1E_u64 ^ ((k as u64) << 40)));
                let radio = RadioConfig {
                    channel,
                    ..scenario.radio.clone()
                };
                let gateway = GatewayConfig {
                    addr16: scenario.gateway.addr16.wrapping_add(k as u16),
                    ..scenario.gateway.clone()
                };
                VirtualOpenMote::new(&radio, &gateway, rng)
            })
            .collect();
        Ok(Simulation {
            scenario,
            schedule,
            stations,
            poses,
            motes,
            gateways,
            options,
            next_slot: 0,
            order: Vec::new(),
            gateway_center: centroid,
        })
    }

    /// The scenario being run.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The factory calibration station `station` transmits in its OOTX info block (the
    /// scenario's, rounded to float16) and distorts its sweeps with; `None` for an ideal
    /// station (zero calibration) or an unknown index.
    pub fn station_calibration(&self, station: usize) -> Option<FactoryCalibration> {
        self.stations.get(station).and_then(|s| s.calibration)
    }

    /// The stations' poses, A first.
    pub fn station_poses(&self) -> &[LighthousePose] {
        &self.poses
    }

    /// The repeating OOTX bits station `station` sends, one per slot: slot `s` carries bit
    /// `s % len`.
    pub fn station_ootx_bits(&self, station: usize) -> &[bool] {
        self.stations
            .get(station)
            .map(|s| s.ootx_bits.as_slice())
            .unwrap_or(&[])
    }

    /// The motes (address, true clock, normal).
    pub fn motes(&self) -> impl ExactSizeIterator<Item = MoteInfo> + '_ {
        self.motes.iter().map(|m| m.info)
    }

    /// Reception counters of mote `index`.
    pub fn reception_stats(&self, index: usize) -> Option<ReceptionStats> {
        self.motes.get(index).map(|m| m.stats)
    }

    /// The firmware's own counters of mote `index`.
    pub fn firmware_stats(&self, index: usize) -> Option<MoteStats> {
        self.motes.get(index).map(|m| m.firmware.stats())
    }

    /// The virtual gateway's counters.
    pub fn gateway_stats(&self) -> GatewayStats {
        let mut sum = GatewayStats::default();
        for g in &self.gateways {
            let s = g.stats();
            sum.frames_transmitted += s.frames_transmitted;
            sum.frames_lost += s.frames_lost;
            sum.frames_collided += s.frames_collided;
            sum.frames_delivered += s.frames_delivered;
            sum.serial_bytes += s.serial_bytes;
            sum.serial_overflows += s.serial_overflows;
            sum.channel_access_failures += s.channel_access_failures;
            sum.encode_errors += s.encode_errors;
        }
        sum
    }

    /// Number of virtual gateways (one per channel of `radio.channels`).
    pub fn gateway_count(&self) -> usize {
        self.gateways.len()
    }

    /// The counters of gateway `k`.
    pub fn gateway_stats_of(&self, k: usize) -> Option<GatewayStats> {
        self.gateways.get(k).map(VirtualOpenMote::stats)
    }

    /// Simulated time reached, seconds (the end of the last slot run).
    pub fn sim_time_s(&self) -> f64 {
        self.next_slot as f64 * SLOT_S
    }

    /// Runs every slot that starts before `t_s`, appending gateway bytes and truth to `out`.
    pub fn run_until(&mut self, t_s: f64, out: &mut SimOutput) {
        let end_slot = if t_s.is_finite() && t_s > 0.0 {
            (t_s / SLOT_S).ceil() as u64
        } else {
            0
        };
        // passes of at most 12 slots (100 ms) keep the buffers small; the channel of one pass is
        // run while the motes of the next one are
        let start = self.next_slot;
        while self.next_slot < end_slot {
            let s1 = end_slot.min(self.next_slot + PASS_SLOTS);
            self.run_slots(self.next_slot, s1, out);
            self.next_slot = s1;
        }
        if self.next_slot > start {
            let until = ctx_end_s(self.next_slot);
            for (k, g) in self.gateways.iter_mut().enumerate() {
                g.advance(until, out.serial_mut(k));
            }
        }
    }

    /// Runs `dt_s` more simulated seconds (rounded up to whole slots) and returns what came out.
    pub fn next_chunk(&mut self, dt_s: f64) -> SimChunk {
        let mut out = SimOutput::default();
        let target = self.sim_time_s() + dt_s.max(0.0);
        self.run_until(target, &mut out);
        SimChunk {
            sim_time_s: self.sim_time_s(),
            gateway_bytes: out.gateway_bytes,
            extra_gateway_bytes: out.extra_gateway_bytes,
            truth: out.truth,
        }
    }

    /// Sends what the motes still hold (partial batches) at the current time.
    pub fn flush(&mut self, out: &mut SimOutput) {
        let now = self.sim_time_s();
        for m in &mut self.motes {
            let mut radio = OutboxRadio {
                outbox: &mut m.outbox,
                now_s: now,
                distance_m: 1.0,
            };
            m.firmware.flush(&mut radio);
        }
        self.submit_frames();
        for (k, g) in self.gateways.iter_mut().enumerate() {
            g.advance(f64::INFINITY, out.serial_mut(k));
        }
    }

    fn run_slots(&mut self, s0: u64, s1: u64, out: &mut SimOutput) {
        let ctx = Ctx {
            schedule: self.schedule,
            stations: &self.stations,
            receiver: &self.scenario.receiver,
            tan_fov: self.scenario.receiver.fov_half_deg.to_radians().tan(),
            cutoff_m: self.scenario.receiver.cutoff_m(),
            record_truth: self.options.record_truth,
            gateway_center: self.gateway_center,
        };
        let threads = self.options.threads.max(1).min(self.motes.len().max(1));
        // frames submitted so far all start before s0: run the channel up to there
        for k in 0..self.gateways.len() {
            out.serial_mut(k);
        }
        let gateways = &mut self.gateways;
        let serial_out = &mut *out;
        let mut run_channels = move || {
            for (k, g) in gateways.iter_mut().enumerate() {
                g.advance(ctx_end_s(s0), serial_out.serial_mut(k));
            }
        };
        if threads <= 1 {
            run_channels();
            for m in &mut self.motes {
                for s in s0..s1 {
                    m.run_slot(s, &ctx);
                }
            }
        } else {
            let per = self.motes.len().div_ceil(threads);
            std::thread::scope(|scope| {
                for part in self.motes.chunks_mut(per) {
                    let ctx = &ctx;
                    scope.spawn(move || {
                        for m in part {
                            for s in s0..s1 {
                                m.run_slot(s, ctx);
                            }
                        }
                    });
                }
                run_channels();
            });
        }
        if self.options.record_truth {
            let first = out.truth.len();
            for m in &mut self.motes {
                out.truth.append(&mut m.truth);
            }
            out.truth[first..]
                .sort_by(|a, b| a.time_s.total_cmp(&b.time_s).then(a.mote.cmp(&b.mote)));
        }
        self.submit_frames();
    }

    fn submit_frames(&mut self) {
        self.order.clear();
        for (mi, m) in self.motes.iter().enumerate() {
            for (fi, f) in m.outbox.frames.iter().enumerate() {
                self.order.push((f.time_s, mi as u32, fi as u32));
            }
        }
        self.order
            .sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        for &(t, mi, fi) in &self.order {
            let m = &self.motes[mi as usize];
            let f = m.outbox.frames[fi as usize];
            let psdu = &m.outbox.bytes[f.start as usize..f.start as usize + f.len as usize];
            self.gateways[m.info.gateway].submit(mi as usize, t, psdu, f.distance_m);
        }
        for m in &mut self.motes {
            m.outbox.clear();
        }
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod approx_tests {
    #[test]
    fn approx_atan_is_close() {
        for i in -4000..=4000 {
            let u = i as f64 / 1000.0;
            let err = super::approx_image_to_angle(u) - (u.atan() + core::f64::consts::FRAC_PI_2);
            assert!(err.abs() < 0.004, "{u}: {err}");
        }
    }
}
