//! The synchronous host pipeline, without I/O: gateway bytes -> reports -> validated
//! measurements -> mote table -> per-mote tracker -> pose and angle JSON handed to a [`Sink`]
//! (and, on request, every mote's status with its clock estimate);
//! and the base stations' info blocks (OOTX, decoded by the motes) -> the daemon-wide station
//! table -> info JSON and the trackers' factory calibration.
//! The daemon's engine task and the `pipeline` bench drive the same code.
use std::collections::BTreeMap;

use lighthouse_geometry::{FactoryCalibration, LighthousePose};
use lighthouse_proto::Axis;
use lighthouse_proto::report::StationInfoRepr;
use lighthouse_track::clock::{TickClock, TickStep, signed_step};
use lighthouse_track::{MAX_LIGHTHOUSES, Measurement, TrackerConfig, trackers::Poses};

use crate::MoteId;
use crate::admission::{Candidates, HeldReport, Offer};
use crate::config::ClockMode;
use crate::decode::{Decoded, GatewayDecoder};
use crate::events::{AnglesEvent, Name, PoseEvent};
use crate::mote_view::StatusContext;
use crate::sample::{MoteStatusSample, SampleTime, StationInfoSample, StationPoseSample};
use crate::settings::PipelineSettings;
use crate::stations::Stations;
use crate::stats::{GatewayCounters, PipelineCounters};
use crate::table::{
    AngleSlot, LastPose, Mote, MoteTable, PendingTimeline, Removal, StoredFix, Switch,
};

/// Errors of building a pipeline.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The tracker could not be built (unknown name, bad pose count, bad tracker config).
    #[error("tracker `{name}`: {source}")]
    Tracker {
        /// The configured tracker name.
        name: String,
        /// The tracker crate's error.
        source: lighthouse_track::TrackError,
    },
    /// More lighthouse poses than the trackers handle, or fewer than two.
    #[error("{got} lighthouse poses given; 2 to {max} are supported")]
    PoseCount {
        /// How many were given.
        got: usize,
        /// The most supported.
        max: usize,
    },
}

/// Receives what the pipeline produces, as typed events (the daemon encodes them with
/// [`crate::encode`]). Default methods ignore the event.
pub trait Sink {
    /// A fix.
    fn pose(&mut self, pose: &PoseEvent<'_>);
    /// A decoded measurement.
    fn angles(&mut self, _angles: &AnglesEvent<'_>) {}
    /// `mote` entered the table.
    fn mote_added(&mut self, _mote: MoteId) {}
    /// `mote` left the table (evicted at the cap or expired).
    fn mote_removed(&mut self, _mote: MoteId, _why: crate::table::Removal) {}
    /// The info block of a base station was first received or changed.
    fn station_info(&mut self, _info: &StationInfoSample) {}
    /// A status of a mote: from [`Pipeline::mote_statuses`], and a last one (state `expired`
    /// / `evicted`) just before [`Sink::mote_removed`].
    fn mote_status(&mut self, _status: &MoteStatusSample) {}
}

pub use crate::mote_view::CLOCK_LOCK_STD_PPM;

/// A forwarded frame read more than this before the newest report already tracked from its
/// mote is dropped as late (`forwarded_late`): a forwarder's backlog (held while it waited for
/// a tracker, or slowed by its link) can arrive seconds after another gateway's copies, when
/// the mote's 8-bit sequence numbers no longer tell a duplicate from a new frame (the window
/// keeps 32), and tracking it out of order would only feed the trackers stale angles. 250 ms
/// is just inside the 32 frames of the sequence window at the 120 frames/s a mote sends at
/// most (267 ms); copies neither rule tells are dropped by content ([`RECENT_FRAMES`]).
pub const FORWARDED_LATE_NS: u64 = 250_000_000;

/// How many forwarded frames the tracker remembers by content (a 64-bit keyed hash of the
/// PSDU: the mote's address, sequence number, payload with its laser ticks, and FCS): a copy
/// of one of them from another gateway is a duplicate however far behind the sequence window
/// it arrives. Two forwarders that both held a backlog (no tracker yet) flush the same frames
/// one after the other; with only the 32-number window, copies further behind passed and,
/// three in a row, were taken as a rewind of the mote's timeline (netns test). 8192 frames
/// are ~4 s of a 16-mote swarm at 120 frames/s each, in ~0.2 MB whatever the mote count (taken
/// as frames come: nothing where no forwarded frame arrives).
pub const RECENT_FRAMES: usize = 8192;

/// The last [`RECENT_FRAMES`] frames' fingerprints, oldest first out.
#[derive(Default)]
struct RecentFrames {
    hasher: std::collections::hash_map::RandomState,
    order: std::collections::VecDeque<u64>,
    seen: std::collections::HashSet<u64>,
}

impl RecentFrames {
    /// Remembers `psdu`; false if it was among the remembered ones (a copy).
    fn insert(&mut self, psdu: &[u8]) -> bool {
        use std::hash::BuildHasher;
        let fingerprint = self.hasher.hash_one(psdu);
        if !self.seen.insert(fingerprint) {
            return false;
        }
        if self.order.len() >= RECENT_FRAMES
            && let Some(old) = self.order.pop_front()
        {
            self.seen.remove(&old);
        }
        self.order.push_back(fingerprint);
        true
    }
}

/// Adds to a gateway's decode counters its share of the change `before -> after` of the
/// totals (the decoder counts into the totals).
fn share_counters(g: &mut GatewayCounters, before: &PipelineCounters, after: &PipelineCounters) {
    g.frames += after.frames - before.frames;
    g.crc_errors += after.crc_errors - before.crc_errors;
    g.framing_errors += after.framing_errors - before.framing_errors;
    g.radio_errors += after.radio_errors - before.radio_errors;
    g.reports += after.decoded_reports - before.decoded_reports;
}

pub use crate::mote_view::{LatestAngle, MOTE_RECENT_S, MoteState};

/// One gateway's decoder (its name is `Pipeline::gateway_names` at the same index).
struct Gateway {
    decoder: GatewayDecoder,
    /// The decode counters of this gateway's bytes.
    counters: GatewayCounters,
    /// A forwarded slot: the forwarder's epoch and the index of the frame expected next.
    forward_next: Option<(u32, u32)>,
}

/// The whole host pipeline for one daemon (any number of gateways, one mote table).
pub struct Pipeline {
    gateways: Vec<Gateway>,
    /// The gateways' names, by index (what samples and statuses say).
    gateway_names: Vec<Name>,
    table: MoteTable,
    counters: PipelineCounters,
    poses: Poses,
    trackers: lighthouse_track::TrackerFactory,
    /// The tracker's name as the samples carry it.
    tracker: Name,
    /// What a sample of a gateway slot that does not exist says (none does: slots are never
    /// removed).
    unknown_gateway: Name,
    tick_hz: f64,
    clock_mode: ClockMode,
    max_age_s: Option<f64>,
    min_angle_rad: f64,
    max_angle_rad: f64,
    restart_backstep_s: f64,
    /// The base stations' info blocks and the votes on them.
    stations: Stations,
    /// The base stations' poses as published, by lighthouse index.
    station_poses: Vec<StationPoseSample>,
    /// New addresses waiting for admission.
    candidates: Candidates,
    /// `validation.jump_confirm_ms` in seconds.
    jump_s: f64,
    /// `validation.timeline_confirm_reports`.
    confirm_reports: usize,
    /// `validation.dedupe_window_ms` in ns (0 = off).
    dedupe_window_ns: u64,
    /// The sequence windows of motes not tracked yet (candidates), with when each was last
    /// heard: a frame two gateways hear before its mote is admitted is taken once, and the
    /// window goes over to the mote when it is admitted. Bounded: cleared when it holds
    /// `max(candidate_slots, 64)` (a flood of new addresses costs only duplicates).
    untracked_seqs: std::collections::HashMap<MoteId, (crate::table::SeqWindow, u64)>,
    /// The tracker role: the last [`RECENT_FRAMES`] forwarded frames by content, so that a
    /// gateway's copy arriving after the sequence window has moved on is still a duplicate.
    recent_frames: RecentFrames,
    untracked_cap: usize,
    decoded: Vec<Decoded>,
    /// Frame security: the keys, the policy, and the last frame counter accepted from each
    /// keyed mote (kept past the mote's expiry, so an old frame cannot come back later; bounded
    /// by the key file, as only a frame with a good MIC adds an entry).
    security: crate::settings::SecuritySettings,
    guard: lighthouse_proto::host::FrameGuard,
}

impl Pipeline {
    /// A pipeline with the tracking, table and validation settings of `config` and the
    /// lighthouse `poses` (index 0 = A). Gateways are added with [`Pipeline::add_gateway`].
    pub fn new(
        config: &PipelineSettings,
        poses: Vec<LighthousePose>,
    ) -> Result<Pipeline, PipelineError> {
        if poses.len() < 2 || poses.len() > MAX_LIGHTHOUSES {
            return Err(PipelineError::PoseCount {
                got: poses.len(),
                max: MAX_LIGHTHOUSES,
            });
        }
        let tracking = &config.tracking;
        let max_age_s =
            (tracking.max_angle_age_ms > 0.0).then_some(tracking.max_angle_age_ms / 1000.0);
        let tracker_config = TrackerConfig {
            max_age_s: max_age_s.unwrap_or(lighthouse_track::DEFAULT_MAX_AGE_S),
            ekf: tracking.ekf.clone(),
        };
        let poses: Poses = poses.into();
        // Checked once here (a bad name or config is a startup error, not a per-mote one); every
        // mote's tracker shares the factory's parameters.
        let mut trackers = lighthouse_track::TrackerFactory::for_kind(
            tracking.tracker,
            poses.clone(),
            &tracker_config,
        )
        .map_err(|source| PipelineError::Tracker {
            name: tracking.tracker.to_string(),
            source,
        })?;
        let pins: BTreeMap<u8, FactoryCalibration> = config
            .calibration
            .pins
            .iter()
            .map(|p| (p.lighthouse, FactoryCalibration { axes: p.rotors }))
            .collect();
        if tracking.factory_calibration {
            for (&lighthouse, calibration) in &pins {
                trackers.set_factory_calibration(usize::from(lighthouse), Some(*calibration));
            }
        }
        let m = &config.motes;
        let v = &config.validation;
        let station_poses = crate::station_pose::station_pose_samples(&poses, &Default::default());
        Ok(Pipeline {
            gateways: Vec::new(),
            gateway_names: Vec::new(),
            table: MoteTable::new(config.motes.max_motes, config.motes.idle_expiry_s),
            counters: PipelineCounters::default(),
            poses,
            trackers,
            tracker: Name::new(tracking.tracker.name()),
            unknown_gateway: Name::new(""),
            tick_hz: tracking.tick_hz,
            clock_mode: tracking.clock,
            max_age_s,
            min_angle_rad: config.validation.min_angle_deg.to_radians(),
            max_angle_rad: config.validation.max_angle_deg.to_radians(),
            restart_backstep_s: config.validation.restart_backstep_ms / 1000.0,
            stations: Stations::new(&config.calibration, pins, tracking.factory_calibration),
            station_poses,
            candidates: Candidates::new(
                m.candidate_slots,
                m.admission_reports,
                m.admission_rate_per_s,
                m.admission_burst,
                tracking.tick_hz,
            ),
            jump_s: v.jump_confirm_ms / 1000.0,
            confirm_reports: (v.timeline_confirm_reports as usize)
                .clamp(1, crate::table::MAX_PENDING_REPORTS),
            dedupe_window_ns: (v.dedupe_window_ms * 1e6) as u64,
            untracked_seqs: Default::default(),
            recent_frames: RecentFrames::default(),
            untracked_cap: m.candidate_slots.max(64),
            decoded: Vec::with_capacity(64),
            security: config.security.clone(),
            guard: lighthouse_proto::host::FrameGuard::new(config.security.accept_unsecured),
        })
    }

    /// Adds a gateway byte stream; returns its index for [`Pipeline::push`]. Its legacy
    /// (address-less) frames are given `legacy_mote`; `check_fcs` selects whether the trailing
    /// 802.15.4 FCS is checked.
    pub fn add_gateway(&mut self, name: &str, legacy_mote: MoteId, check_fcs: bool) -> usize {
        self.gateway_names.push(Name::new(name));
        self.gateways.push(Gateway {
            decoder: GatewayDecoder::new(legacy_mote, check_fcs),
            counters: GatewayCounters::default(),
            forward_next: None,
        });
        self.gateways.len() - 1
    }

    /// Names of the gateways, by index.
    pub fn gateway_names(&self) -> impl Iterator<Item = &str> {
        self.gateway_names.iter().map(Name::as_str)
    }

    /// Feeds bytes read from gateway `gateway` at host time `host_unix_ns` (any chunking).
    /// An unknown gateway index is ignored.
    pub fn push(&mut self, gateway: usize, bytes: &[u8], host_unix_ns: u64, sink: &mut impl Sink) {
        let Some(gw) = self.gateways.get_mut(gateway) else {
            return;
        };
        let mut decoded = std::mem::take(&mut self.decoded);
        decoded.clear();
        let before = self.counters;
        gw.decoder
            .push(bytes, &*self.security.keyring, &mut self.counters, |d| {
                decoded.push(d)
            });
        share_counters(&mut gw.counters, &before, &self.counters);
        self.file_decoded(gateway, host_unix_ns, None, &mut decoded, sink);
        self.decoded = decoded;
    }

    /// Feeds one batch a forwarder put on `<prefix>/gateway/<id>/frames`
    /// ([`lighthouse_proto::forward`]) as gateway `gateway`'s input: each radio frame decoded
    /// as if its `'P'` frame had been read here, at the forwarder's read time. A batch that does
    /// not parse is counted (`forwarded_malformed`) and dropped; frames skipped in the
    /// forwarder's frame index are counted lost (`forwarded_lost`; a new epoch, a forwarder
    /// restart, starts the index again).
    pub fn push_forwarded(&mut self, gateway: usize, batch: &[u8], sink: &mut impl Sink) {
        let Some(gw) = self.gateways.get_mut(gateway) else {
            return;
        };
        let batch = match lighthouse_proto::forward::Batch::new_checked(batch) {
            Ok(batch) => batch,
            Err(_) => {
                self.counters.forwarded_malformed += 1;
                gw.counters.framing_errors += 1;
                return;
            }
        };
        self.counters.forwarded_batches += 1;
        let (epoch, first) = (batch.epoch(), batch.first_frame());
        if let Some((e, next)) = gw.forward_next
            && e == epoch
            && first > next
        {
            self.counters.forwarded_lost += u64::from(first - next);
        }
        gw.forward_next = Some((epoch, first.wrapping_add(u32::from(batch.count()))));
        let mut decoded = std::mem::take(&mut self.decoded);
        for frame in batch.frames() {
            let Some(gw) = self.gateways.get_mut(gateway) else {
                break;
            };
            decoded.clear();
            let before = self.counters;
            self.counters.forwarded_frames += 1;
            self.counters.bytes += frame.psdu.len() as u64;
            let sniffed = lighthouse_proto::gateway::SnifferFrame {
                gateway_addr: frame.gateway_addr,
                psdu: frame.psdu,
                channel: frame.channel,
            };
            gw.decoder
                .push_sniffed(sniffed, &*self.security.keyring, &mut self.counters, |d| {
                    decoded.push(d)
                });
            share_counters(&mut gw.counters, &before, &self.counters);
            // decoded (the gateway's counters count what it heard), tracked once
            if !self.recent_frames.insert(frame.psdu) {
                self.counters.duplicate_frames += 1;
                continue;
            }
            self.file_decoded(
                gateway,
                frame.host_ns,
                Some(FORWARDED_LATE_NS),
                &mut decoded,
                sink,
            );
        }
        self.decoded = decoded;
    }

    /// Tracks the items decoded from gateway `gateway` at `host_unix_ns`: drops the records of
    /// duplicate and unauthentic frames (and, with `late_ns`, of frames read more than that
    /// before the mote's latest tracked report), files the reports and station infos.
    fn file_decoded(
        &mut self,
        gateway: usize,
        host_unix_ns: u64,
        late_ns: Option<u64>,
        decoded: &mut Vec<Decoded>,
        sink: &mut impl Sink,
    ) {
        // Whether the records of the current frame are dropped (a duplicate frame), and the
        // sequence number of a frame from a mote not tracked yet (marked seen if it is admitted
        // by one of the frame's reports).
        let mut skip = false;
        let mut untracked: Option<(MoteId, u8)> = None;
        for item in decoded.drain(..) {
            if let Some((mote, seq)) = untracked
                && let Some(m) = self.table.get_mut(&mote)
            {
                match self.untracked_seqs.remove(&mote) {
                    Some((window, _)) => m.seqs = window,
                    None => {
                        m.seqs.accept(seq, 0, self.dedupe_window_ns);
                    }
                }
                untracked = None;
            }
            match item {
                Decoded::Frame {
                    mote,
                    seq,
                    frame_counter,
                } => {
                    skip = false;
                    untracked = None;
                    if let Some(late) = late_ns
                        && let Some(m) = self.table.get_mut(&mote)
                        && host_unix_ns.saturating_add(late) < m.last_host_ns
                    {
                        skip = true;
                        self.counters.forwarded_late += 1;
                        continue;
                    }
                    if !self.frame_is_authentic(mote, frame_counter) {
                        skip = true;
                        continue;
                    }
                    let Some(seq) = seq.filter(|_| self.dedupe_window_ns > 0) else {
                        continue;
                    };
                    match self.table.get_mut(&mote) {
                        Some(m) => {
                            let silent = host_unix_ns.saturating_sub(m.last_host_ns);
                            if !m.seqs.accept(seq, silent, self.dedupe_window_ns) {
                                skip = true;
                                self.counters.duplicate_frames += 1;
                            }
                        }
                        None => {
                            if self.untracked_seqs.len() >= self.untracked_cap
                                && !self.untracked_seqs.contains_key(&mote)
                            {
                                self.untracked_seqs.clear();
                            }
                            let (window, last) = self.untracked_seqs.entry(mote).or_default();
                            let silent = host_unix_ns.saturating_sub(*last);
                            if window.accept(seq, silent, self.dedupe_window_ns) {
                                *last = host_unix_ns.max(*last);
                                untracked = Some((mote, seq));
                            } else {
                                skip = true;
                                self.counters.duplicate_frames += 1;
                            }
                        }
                    }
                }
                _ if skip => {}
                Decoded::Report {
                    mote,
                    lighthouse,
                    axis,
                    sync_ticks,
                    sweep_ticks,
                } => self.on_report(
                    gateway as u16,
                    host_unix_ns,
                    mote,
                    lighthouse,
                    axis,
                    sync_ticks,
                    sweep_ticks,
                    sink,
                ),
                Decoded::StationInfo { mote, info } => {
                    self.on_station_info(gateway as u16, host_unix_ns, mote, info, sink)
                }
                Decoded::Imu => {}
            }
        }
        if let Some((mote, seq)) = untracked
            && let Some(m) = self.table.get_mut(&mote)
        {
            match self.untracked_seqs.remove(&mote) {
                Some((window, _)) => m.seqs = window,
                None => {
                    m.seqs.accept(seq, 0, self.dedupe_window_ns);
                }
            }
        }
    }

    /// Whether a framed frame from `mote` may be tracked, by the security policy: a secured one
    /// (its MIC already checked) only with a frame counter above the last accepted from that
    /// mote; an unsecured one only from a mote without a key (or with
    /// `security.accept_unsecured`). Counts the refusals.
    fn frame_is_authentic(&mut self, mote: MoteId, frame_counter: Option<u32>) -> bool {
        let MoteId::Extended(address) = mote else {
            return frame_counter.is_none();
        };
        let sender = lighthouse_proto::host::Sender {
            address: lighthouse_proto::mac::Address::Extended(address),
            seq: None,
            frame_counter,
        };
        match self.guard.check(&sender, &*self.security.keyring) {
            Ok(()) => true,
            Err(lighthouse_proto::host::GuardReject::Replayed) => {
                self.counters.security_replayed += 1;
                false
            }
            Err(lighthouse_proto::host::GuardReject::Unsecured) => {
                self.counters.security_unsecured_refused += 1;
                false
            }
        }
    }

    /// Expires motes silent for longer than the idle expiry (call periodically); each gets a
    /// last status (state `expired`) before [`Sink::mote_removed`].
    pub fn expire(&mut self, now_unix_ns: u64, sink: &mut impl Sink) {
        let counters = &mut self.counters;
        let ctx = StatusContext {
            gateways: &self.gateway_names,
            tracker: self.tracker.as_str(),
            nominal_hz: self.tick_hz,
        };
        self.table.expire(now_unix_ns, |id, mote, why| {
            counters.expired += 1;
            tracing::info!(mote = %id, "mote expired");
            sink.mote_status(&ctx.status(id, mote, now_unix_ns, Some(why)));
            sink.mote_removed(id, why);
        });
    }

    /// Hands the status of every mote in the table at host time `now_unix_ns` to
    /// `sink.mote_status` (the daemon calls it every `log.status_interval_s`).
    pub fn mote_statuses(&mut self, now_unix_ns: u64, sink: &mut impl Sink) {
        let ctx = self.status_context();
        for (id, mote) in self.table.iter() {
            sink.mote_status(&ctx.status(*id, mote, now_unix_ns, None));
        }
    }

    /// The status of `mote` at host time `now_unix_ns`, if it is in the table.
    pub fn mote_status(&self, mote: MoteId, now_unix_ns: u64) -> Option<MoteStatusSample> {
        let m = self.table.get(&mote)?;
        Some(self.status_context().status(mote, m, now_unix_ns, None))
    }

    /// What a mote status needs besides the mote (borrowed from the pipeline).
    fn status_context(&self) -> StatusContext<'_> {
        StatusContext {
            gateways: &self.gateway_names,
            tracker: self.tracker.as_str(),
            nominal_hz: self.tick_hz,
        }
    }

    /// The configured tracker's name (`tracking.tracker`).
    pub fn tracker_name(&self) -> &str {
        self.tracker.as_str()
    }

    /// The decode counters of gateway `gateway`'s bytes (`None`: no such gateway).
    pub fn gateway_counters(&self, gateway: usize) -> Option<GatewayCounters> {
        self.gateways.get(gateway).map(|g| g.counters)
    }

    /// The counters since start.
    pub fn counters(&self) -> PipelineCounters {
        let mut c = self.counters;
        let a = self.candidates.counters;
        c.candidate_reports = a.offered;
        c.candidates_discarded = a.discarded;
        c.candidates_replaced = a.replaced;
        c.candidates_no_slot = a.no_slot;
        c.admissions_throttled = a.throttled;
        c
    }

    /// How many motes are in the table.
    pub fn mote_count(&self) -> usize {
        self.table.len()
    }

    /// The ids of the motes in the table (any order).
    pub fn motes(&self) -> impl Iterator<Item = MoteId> + '_ {
        self.table.iter().map(|(id, _)| *id)
    }

    /// Bytes taken by the mote table's entries and their trackers' inline state.
    pub fn table_bytes(&self) -> usize {
        self.table.bytes()
    }

    /// The latest pose of `mote`, if it has one.
    pub fn latest_pose(&self, mote: MoteId) -> Option<PoseEvent<'_>> {
        let m = self.table.get(&mote)?;
        let last = m.last_pose.as_ref()?;
        Some(self.pose_event(mote, last))
    }

    /// The event of `mote`'s pose `last`.
    fn pose_event<'a>(&'a self, mote: MoteId, last: &'a LastPose) -> PoseEvent<'a> {
        PoseEvent {
            mote,
            last,
            tracker: &self.tracker,
            gateway: self.gateway_name(last.gateway),
            poses: &self.poses,
        }
    }

    /// The name of gateway slot `gateway`.
    fn gateway_name(&self, gateway: u16) -> &Name {
        self.gateway_names
            .get(usize::from(gateway))
            .unwrap_or(&self.unknown_gateway)
    }

    /// The state of one mote: its latest angle per lighthouse and axis with their times, and
    /// its counters.
    pub fn mote_state(&self, mote: MoteId) -> Option<MoteState> {
        let m = self.table.get(&mote)?;
        Some(MoteState::of(m, self.gateway_name(m.gateway).as_str()))
    }

    /// The lighthouse indices whose base-station info block is known, ascending.
    pub fn station_lighthouses(&self) -> impl Iterator<Item = u8> + '_ {
        self.stations.lighthouses()
    }

    /// The latest info block of base station `lighthouse` (whichever mote reported it last),
    /// with the station's pose.
    pub fn station_info(&self, lighthouse: u8) -> Option<StationInfoSample> {
        let s = self.stations.get(lighthouse)?;
        let gateway = self.gateway_name(s.gateway).as_str();
        let mut sample = StationInfoSample::new(&s.info, s.mote, gateway, s.host_ns);
        sample.pose = self.station_pose(lighthouse).cloned();
        Some(sample)
    }

    /// Names the stations and records the world frame of their poses (from the poses file)
    /// in the station-pose samples.
    pub fn describe_stations(&mut self, descriptions: &crate::StationDescriptions) {
        self.station_poses = crate::station_pose::station_pose_samples(&self.poses, descriptions);
    }

    /// The pose of base station `lighthouse` as published (none beyond the poses file).
    pub fn station_pose(&self, lighthouse: u8) -> Option<&StationPoseSample> {
        self.station_poses.get(usize::from(lighthouse))
    }

    /// Every base station's pose, by index.
    pub fn station_poses(&self) -> &[StationPoseSample] {
        &self.station_poses
    }

    /// The factory calibration given to the trackers for `lighthouse` (none: no info block yet,
    /// `tracking.factory_calibration` off, or a block with non-finite values).
    pub fn applied_calibration(&self, lighthouse: u8) -> Option<FactoryCalibration> {
        self.stations.get(lighthouse).and_then(|s| s.applied)
    }

    /// The latest position of some mote with a pose (for the summary line).
    pub fn sample_position(&self) -> Option<(MoteId, [f64; 3])> {
        self.table
            .iter()
            .filter_map(|(id, m)| m.last_pose.map(|p| (*id, p.fix.position_m())))
            .min_by_key(|(id, _)| *id)
    }

    /// A base station's info block from `mote`. Trusted only as far as it goes
    /// (`docs/config.md`, "Base-station calibration trust"): from a tracked (admitted) mote, with
    /// every calibration value finite and physically plausible
    /// ([`FactoryCalibration::check_plausible`]); a new or changed block is stored, published
    /// and (factory calibration on, the index not pinned) given to every tracker only once
    /// `calibration.quorum` distinct motes sent it within `calibration.vote_window_s`. An
    /// invalid block never replaces a valid one.
    fn on_station_info(
        &mut self,
        gateway: u16,
        host_ns: u64,
        mote: MoteId,
        info: StationInfoRepr,
        sink: &mut impl Sink,
    ) {
        let lighthouse = info.lighthouse;
        if self.table.get(&mote).is_none() {
            self.counters.station_info_unadmitted += 1;
            return;
        }
        let Some(target) = self
            .stations
            .offer(gateway, host_ns, mote, info, &mut self.counters)
        else {
            return;
        };
        if let Some(target) = target {
            let index = usize::from(lighthouse);
            // motes seen from now on get it from the factory, the tracked ones directly
            self.trackers.set_factory_calibration(index, target);
            for (_, m) in self.table.iter_mut() {
                m.tracker.set_factory_calibration(index, target);
            }
        }
        if let Some(sample) = self.station_info(lighthouse) {
            sink.station_info(&sample);
        }
    }

    /// One decoded report: to the mote if it is tracked, else to the candidates (admission).
    #[allow(clippy::too_many_arguments)]
    fn on_report(
        &mut self,
        gateway: u16,
        host_ns: u64,
        mote_id: MoteId,
        lighthouse: u8,
        axis: Axis,
        sync_ticks: u32,
        sweep_ticks: u32,
        sink: &mut impl Sink,
    ) {
        if usize::from(lighthouse) >= self.poses.len() {
            self.counters.bad_lighthouse += 1;
            return;
        }
        let report = HeldReport {
            lighthouse,
            axis,
            sync_ticks,
            sweep_ticks,
            host_ns,
        };
        if self.table.get(&mote_id).is_some() {
            self.feed(gateway, mote_id, vec![report], sink);
            return;
        }
        let angle = lighthouse_proto::pulse::sweep_ticks_to_angle_rad(sweep_ticks, self.tick_hz);
        if !(angle > self.min_angle_rad && angle < self.max_angle_rad) {
            self.counters.invalid_angles += 1;
            return;
        }
        let Offer::Admit(held) = self.candidates.offer(gateway, mote_id, report) else {
            return;
        };
        self.admit(gateway, host_ns, mote_id, sink);
        self.feed(gateway, mote_id, held, sink);
    }

    /// Puts a new mote in the table (evicting the longest idle at the cap).
    fn admit(&mut self, gateway: u16, host_ns: u64, mote_id: MoteId, sink: &mut impl Sink) {
        let counters = &mut self.counters;
        let ctx = StatusContext {
            gateways: &self.gateway_names,
            tracker: self.tracker.as_str(),
            nominal_hz: self.tick_hz,
        };
        self.table.make_room(|id, mote, why| {
            counters.evictions += 1;
            tracing::debug!(mote = %id, "mote evicted: table full");
            sink.mote_status(&ctx.status(id, mote, host_ns, Some(why)));
            sink.mote_removed(id, why);
        });
        let tracker = self.trackers.build();
        let clock = TickClock::new(self.clock_mode, self.tick_hz);
        self.table.insert(
            mote_id,
            Mote::new(gateway, host_ns, self.poses.len(), clock, tracker),
        );
        self.counters.motes_added += 1;
        sink.mote_added(mote_id);
    }

    /// Feeds reports of a tracked mote in order; a confirmed timeline switch puts its held
    /// reports first in line.
    fn feed(
        &mut self,
        gateway: u16,
        mote_id: MoteId,
        reports: Vec<HeldReport>,
        sink: &mut impl Sink,
    ) {
        let mut queue: std::collections::VecDeque<HeldReport> = reports.into();
        while let Some(r) = queue.pop_front() {
            if let Some(replay) = self.timed_report(gateway, mote_id, r, sink) {
                for held in replay.into_iter().rev() {
                    queue.push_front(held);
                }
            }
        }
    }

    /// The tick checks of one report of a tracked mote. A report on the mote's timeline (a
    /// forward step of at most `validation.jump_confirm_ms`) is measured; one that would
    /// restart the mote (time more than `validation.restart_backstep_ms` back), jump it ahead
    /// or step it back is held as evidence for a new timeline, taken only when
    /// `validation.timeline_confirm_reports` consistent reports agree and none arrived on the
    /// current one meanwhile: then the held reports are returned for replay. One report far
    /// ahead or behind (forged, replayed or corrupt) moves nothing; if it was accepted (ahead by
    /// less than the jump bound), the mote's next reports rewind it.
    fn timed_report(
        &mut self,
        gateway: u16,
        mote_id: MoteId,
        r: HeldReport,
        sink: &mut impl Sink,
    ) -> Option<Vec<HeldReport>> {
        let mote = self.table.get_mut(&mote_id)?;
        mote.counters.reports = mote.counters.reports.wrapping_add(1);

        let rate = mote.clock.rate_hz(self.tick_hz);
        let angle_rad = lighthouse_proto::pulse::sweep_ticks_to_angle_rad(r.sweep_ticks, rate);
        if !(angle_rad > self.min_angle_rad && angle_rad < self.max_angle_rad) {
            self.counters.invalid_angles += 1;
            mote.counters.rejected = mote.counters.rejected.wrapping_add(1);
            return None;
        }
        let backstep_ticks = (self.restart_backstep_s * rate) as u64;
        let switch = match mote.ticks.last() {
            None => None,
            Some(last) => {
                let step = i64::from(signed_step(last as u32, r.sync_ticks));
                if step >= 0 {
                    (self.jump_s > 0.0 && step as f64 / rate > self.jump_s).then_some(Switch::Jump)
                } else if step.unsigned_abs() > backstep_ticks {
                    Some(Switch::Restart)
                } else {
                    // An impossible tick, unless the reports after it agree (a rewind).
                    self.counters.bad_ticks += 1;
                    mote.counters.rejected = mote.counters.rejected.wrapping_add(1);
                    Some(Switch::Rewind)
                }
            }
        };
        let Some(switch) = switch else {
            if let Some(alts) = mote.pending.take() {
                self.counters.timeline_rejected += alts.len() as u64;
            }
            let TickStep::Forward(ticks) = mote.ticks.step(r.sync_ticks, u64::MAX) else {
                return None;
            };
            self.measure(gateway, mote_id, r, ticks, angle_rad, sink);
            return None;
        };
        // Evidence for another timeline: it extends the alternative it continues, else starts
        // one (replacing the one with fewer reports when two are held).
        // (a pending timeline goes on in steps of at most the jump bound, or 1 s when off)
        let max_step = (if self.jump_s > 0.0 { self.jump_s } else { 1.0 } * rate) as u64;
        let alts = mote.pending.get_or_insert_with(Default::default);
        let k = match alts
            .iter()
            .position(|p| p.continues(r.sync_ticks, max_step))
        {
            Some(k) => {
                alts[k].reports.push(r);
                k
            }
            None => {
                if alts.len() >= 2 {
                    self.counters.timeline_rejected += 1;
                    let weakest = usize::from(alts[1].reports.len() < alts[0].reports.len());
                    alts.swap_remove(weakest);
                }
                alts.push(PendingTimeline {
                    switch,
                    reports: vec![r],
                });
                alts.len() - 1
            }
        };
        if alts[k].reports.len() < self.confirm_reports {
            self.counters.timeline_held += 1;
            return None;
        }
        let pending = alts.swap_remove(k);
        mote.pending = None;
        match pending.switch {
            Switch::Restart => {
                self.counters.clock_resets += 1;
                mote.counters.restarts = mote.counters.restarts.wrapping_add(1);
                tracing::info!(mote = %mote_id, "mote clock went back: restart, state reset");
                mote.reset();
            }
            Switch::Jump => {
                self.counters.timeline_jumps += 1;
                tracing::info!(mote = %mote_id, "mote time jumped ahead (confirmed)");
                if let Some(first) = pending.reports.first() {
                    mote.ticks.jump_to(first.sync_ticks);
                }
            }
            Switch::Rewind => {
                // The latest accepted report was ahead of the mote's real time: the track
                // built on it is dropped, the clock estimate (which rejects off-grid syncs) kept.
                self.counters.timeline_rewinds += 1;
                tracing::warn!(mote = %mote_id, "mote time was ahead of its reports: rewound");
                if let Some(first) = pending.reports.first() {
                    mote.ticks.rewind_to(first.sync_ticks);
                }
                mote.last_mote_s = f64::NEG_INFINITY;
                mote.angles.fill([AngleSlot::EMPTY; 2]);
                mote.tracker.reset();
            }
        }
        Some(pending.reports)
    }

    /// Measures one report on the mote's timeline (`ticks` = its unwrapped sync): angle slot,
    /// angles sample, tracker, pose.
    fn measure(
        &mut self,
        gateway: u16,
        mote_id: MoteId,
        r: HeldReport,
        ticks: u64,
        angle_rad: f64,
        sink: &mut impl Sink,
    ) {
        let Some(mote) = self.table.get_mut(&mote_id) else {
            return;
        };
        let (lighthouse, axis, sync_ticks, sweep_ticks, host_ns) = (
            usize::from(r.lighthouse),
            r.axis,
            r.sync_ticks,
            r.sweep_ticks,
            r.host_ns,
        );
        mote.gateway = gateway;
        mote.last_host_ns = mote.last_host_ns.max(host_ns);
        let rate = mote.clock.rate_hz(self.tick_hz);
        let rate_std_ppm = mote.clock.std_ppm();
        // The angle is measured when the laser crosses the mote, `sweep_ticks` after the sync
        // (2.8-5.6 ms at +-30 deg, up to 8.3 ms): that is the measurement's time for the
        // tracker. Keep the mote's time non-decreasing even if the rate estimate moves.
        let sync_s = mote
            .clock
            .observe_sync(lighthouse, sync_ticks, ticks, self.tick_hz);
        let mote_s = (sync_s + f64::from(sweep_ticks) / rate).max(mote.last_mote_s);
        mote.last_mote_s = mote_s;
        mote.angles[lighthouse][axis.index()] = AngleSlot {
            angle_rad: angle_rad as f32,
            mote_ticks: sync_ticks,
            mote_s,
            host_ns,
        };
        self.counters.measurements += 1;
        let gateway_name = self
            .gateway_names
            .get(usize::from(gateway))
            .unwrap_or(&self.unknown_gateway);
        // The measurement's tick: the laser hit (the unwrapped sync plus the sweep).
        let hit_ticks = ticks + u64::from(sweep_ticks);
        sink.angles(&AnglesEvent {
            mote: mote_id,
            seq: mote.measurement_seq,
            time: SampleTime {
                host_unix_ns: host_ns,
                mote_ticks: hit_ticks,
                mote_s,
            },
            lighthouse: lighthouse as u8,
            axis,
            angle_rad,
            sweep_ticks,
            gateway: gateway_name,
        });
        mote.measurement_seq += 1;

        let measurement = Measurement {
            lighthouse,
            axis,
            angle_rad,
            time_s: mote_s,
        };
        let Some(fix) = mote.tracker.update(&measurement) else {
            return;
        };
        if self.max_age_s.is_some_and(|max| fix.max_age_s > max) {
            self.counters.refused_stale += 1;
            mote.counters.refused_stale = mote.counters.refused_stale.wrapping_add(1);
            return;
        }
        if !fix.position_m.iter().all(|v| v.is_finite()) {
            self.counters.invalid_angles += 1;
            return;
        }
        let mut ages_s = [[f32::NAN; 2]; MAX_LIGHTHOUSES];
        for (l, slots) in mote.angles.iter().enumerate() {
            for (a, slot) in slots.iter().enumerate() {
                if slot.is_set() {
                    ages_s[l][a] = (fix.time_s - slot.mote_s).max(0.0) as f32;
                }
            }
        }
        let last = LastPose {
            fix: StoredFix::new(&fix),
            seq: mote.next_fix_seq(),
            mote_ticks: hit_ticks,
            host_ns,
            gateway,
            ages_s,
            clock_rate_hz: rate,
            clock_std_ppm: rate_std_ppm.map_or(f32::NAN, |s| s as f32),
        };
        mote.last_pose = Some(last);
        mote.counters.fixes = mote.counters.fixes.wrapping_add(1);
        self.counters.fixes += 1;
        sink.pose(&PoseEvent {
            mote: mote_id,
            last: &last,
            tracker: &self.tracker,
            gateway: gateway_name,
            poses: &self.poses,
        });
    }
}

impl Removal {
    /// `evicted` or `expired`.
    pub fn as_str(self) -> &'static str {
        match self {
            Removal::Evicted => "evicted",
            Removal::Expired => "expired",
        }
    }
}

#[cfg(test)]
pub(crate) mod tests;
