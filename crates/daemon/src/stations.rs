//! The base stations as the motes report them: each lighthouse index's OOTX info block,
//! trusted only as far as it goes (`docs/config.md`, "Base-station calibration trust"): a
//! plausible calibration, agreed by `calibration.quorum` distinct motes within
//! `calibration.vote_window_s`, a pinned calibration kept over the motes' one.
use std::collections::BTreeMap;

use lighthouse_geometry::FactoryCalibration;
use lighthouse_proto::report::StationInfoRepr;

use crate::MoteId;
use crate::config::CalibrationConfig;
use crate::stats::PipelineCounters;

/// Most distinct blocks voted on per lighthouse index, and most voters kept per block.
const MAX_BLOCKS_PER_INDEX: usize = 8;
const MAX_VOTERS_PER_BLOCK: usize = 64;

/// The motes that sent one info block (for the quorum), with when each last did.
#[derive(Debug, Clone)]
struct Vote {
    info: StationInfoRepr,
    voters: Vec<(MoteId, u64)>,
}

/// What the daemon knows about one base station (by lighthouse index).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Station {
    pub info: StationInfoRepr,
    /// The mote that last reported it, through which gateway, when.
    pub mote: MoteId,
    pub gateway: u16,
    pub host_ns: u64,
    /// The calibration given to the trackers for this index (factory calibration on).
    pub applied: Option<FactoryCalibration>,
}

/// The info blocks and the votes on them.
#[derive(Debug, Clone)]
pub(crate) struct Stations {
    /// The info block per lighthouse index that a quorum of motes agreed on.
    known: BTreeMap<u8, Station>,
    /// Blocks reported per lighthouse index, with their voters.
    votes: BTreeMap<u8, Vec<Vote>>,
    /// Distinct motes needed to take a block (`calibration.quorum`).
    quorum: usize,
    vote_window_ns: u64,
    /// Calibrations fixed in the config, by lighthouse index.
    pins: BTreeMap<u8, FactoryCalibration>,
    /// Whether the trackers get the calibrations (`tracking.factory_calibration`).
    factory_calibration: bool,
}

impl Stations {
    /// None known yet.
    pub(crate) fn new(
        config: &CalibrationConfig,
        pins: BTreeMap<u8, FactoryCalibration>,
        factory_calibration: bool,
    ) -> Stations {
        Stations {
            known: BTreeMap::new(),
            votes: BTreeMap::new(),
            quorum: config.quorum.max(1) as usize,
            vote_window_ns: (config.vote_window_s * 1e9) as u64,
            pins,
            factory_calibration,
        }
    }

    /// The lighthouse indices whose block is known, ascending.
    pub(crate) fn lighthouses(&self) -> impl Iterator<Item = u8> + '_ {
        self.known.keys().copied()
    }

    /// The block in use for `lighthouse`.
    pub(crate) fn get(&self, lighthouse: u8) -> Option<&Station> {
        self.known.get(&lighthouse)
    }

    /// A block from `mote` (a tracked one). `None`: nothing new to publish (an implausible
    /// block, the known one again, or a vote short of the quorum). `Some(change)`: the block
    /// is taken and is to be published; `change` is the calibration the trackers get for its
    /// index when it differs from the one they have (`Some(None)`: none any more).
    #[allow(clippy::option_option)]
    pub(crate) fn offer(
        &mut self,
        gateway: u16,
        host_ns: u64,
        mote: MoteId,
        info: StationInfoRepr,
        counters: &mut PipelineCounters,
    ) -> Option<Option<Option<FactoryCalibration>>> {
        let lighthouse = info.lighthouse;
        let calibration = FactoryCalibration::from_rotors(&info.info.fcal);
        if let Err(why) = calibration.check_plausible() {
            counters.station_info_invalid += 1;
            if counters.station_info_invalid.is_power_of_two() {
                tracing::warn!(
                    lighthouse,
                    mote = %mote,
                    cause = %why,
                    invalid = counters.station_info_invalid,
                    "base station info with an implausible calibration: ignored"
                );
            }
            return None;
        }
        if let Some(known) = self.known.get_mut(&lighthouse)
            && known.info == info
        {
            known.mote = mote;
            known.gateway = gateway;
            known.host_ns = host_ns;
            return None;
        }
        // A vote for this block.
        let window = self.vote_window_ns;
        let votes = self.votes.entry(lighthouse).or_default();
        for v in votes.iter_mut() {
            v.voters
                .retain(|(_, t)| host_ns.saturating_sub(*t) <= window);
        }
        votes.retain(|v| !v.voters.is_empty());
        let k = match votes.iter().position(|v| v.info == info) {
            Some(k) => k,
            None => {
                if votes.len() >= MAX_BLOCKS_PER_INDEX
                    && let Some((weakest, _)) =
                        votes.iter().enumerate().min_by_key(|(_, v)| v.voters.len())
                {
                    votes.swap_remove(weakest);
                }
                votes.push(Vote {
                    info,
                    voters: Vec::new(),
                });
                votes.len() - 1
            }
        };
        let vote = &mut votes[k];
        match vote.voters.iter().position(|(m, _)| *m == mote) {
            Some(i) => vote.voters[i].1 = host_ns,
            None if vote.voters.len() < MAX_VOTERS_PER_BLOCK => vote.voters.push((mote, host_ns)),
            None => {}
        }
        let agreed = vote.voters.len();
        if let Some(known) = self.known.get(&lighthouse) {
            counters.station_info_conflicts += 1;
            if counters.station_info_conflicts.is_power_of_two() {
                tracing::warn!(
                    lighthouse,
                    id = %format_args!("{:08x}", info.info.id),
                    mote = %mote,
                    known_id = %format_args!("{:08x}", known.info.info.id),
                    known_mote = %known.mote,
                    agreed,
                    quorum = self.quorum,
                    "a mote reports a base-station block that differs from the one in use"
                );
            }
        }
        if agreed < self.quorum {
            counters.station_info_pending += 1;
            return None;
        }
        self.votes.remove(&lighthouse);
        counters.station_info_changed += 1;
        let i = &info.info;
        tracing::info!(
            lighthouse,
            id = %format_args!("{:08x}", i.id),
            mode = i.mode_current,
            fw = i.firmware_version(),
            protocol = i.protocol_version(),
            mote = %mote,
            motes = agreed,
            "base station info"
        );
        let pinned = self.pins.get(&lighthouse).copied();
        let target = if let Some(pin) = pinned {
            if pin != calibration {
                tracing::warn!(
                    lighthouse,
                    "the motes' block differs from the pinned calibration: the pin stays"
                );
            }
            self.factory_calibration.then_some(pin)
        } else {
            self.factory_calibration.then_some(calibration)
        };
        let applied = self.known.get(&lighthouse).and_then(|s| s.applied);
        self.known.insert(
            lighthouse,
            Station {
                info,
                mote,
                gateway,
                host_ns,
                applied: target,
            },
        );
        Some((target != applied).then_some(target))
    }
}
