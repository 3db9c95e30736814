//! Gateway bytes -> sweep reports: the proto crate's HDLC stream decoder, then the 802.15.4
//! frame (framed form with the mote's address, or the paper's legacy 9-byte form mapped to the
//! gateway's configured mote id), then the reports and base-station info blocks inside, all by
//! `lighthouse_proto::host`. Every bad piece is counted here.
use lighthouse_proto::Axis;
use lighthouse_proto::host::{self, Event, Sender};
use lighthouse_proto::mac::Address;
use lighthouse_proto::radio::FcsMode;
use lighthouse_proto::report::StationInfoRepr;

use crate::MoteId;
use crate::stats::PipelineCounters;

/// One decoded item of a gateway's stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Decoded {
    /// A sweep report.
    Report {
        /// Whose.
        mote: MoteId,
        /// Lighthouse index as sent (not yet checked against the poses).
        lighthouse: u8,
        /// Which sweep.
        axis: Axis,
        /// Mote ticks of the sync pulse (u32, wraps).
        sync_ticks: u32,
        /// Ticks from sync to laser.
        sweep_ticks: u32,
    },
    /// An IMU record (counted, not tracked yet).
    Imu,
    /// The start of a framed 802.15.4 frame from `mote`: the items up to the next `Frame`
    /// are its records. Its sequence number is what duplicates are found by.
    Frame {
        /// The frame's source.
        mote: MoteId,
        /// Its 802.15.4 sequence number (absent when the frame suppresses it).
        seq: Option<u8>,
    },
    /// A base station's info block as a mote decoded it from the station's OOTX frames.
    StationInfo {
        /// The mote that sent it.
        mote: MoteId,
        /// The block, with the lighthouse index the mote gave it.
        info: StationInfoRepr,
    },
}

/// The decoder of one gateway's byte stream.
pub(crate) struct GatewayDecoder {
    decoder: host::Decoder,
    legacy_mote: MoteId,
}

/// The mote of a framed frame's sender (`None` for a frame without a source address).
fn mote_of(sender: &Sender) -> Option<MoteId> {
    match sender.address {
        Address::Extended(a) => Some(MoteId::Extended(a)),
        Address::Short(a) => Some(MoteId::Short(a)),
        Address::Absent => None,
    }
}

impl GatewayDecoder {
    /// A decoder whose legacy frames belong to `legacy_mote`; `check_fcs` selects whether the
    /// two trailing MAC bytes are a real FCS (OpenWSN's sniffer leaves them stale).
    pub(crate) fn new(legacy_mote: MoteId, check_fcs: bool) -> Self {
        GatewayDecoder {
            decoder: host::Decoder::new(if check_fcs {
                FcsMode::Check
            } else {
                FcsMode::Ignore
            }),
            legacy_mote,
        }
    }

    /// Feeds bytes (any chunking); calls `out` for every decoded item, in stream order.
    pub(crate) fn push(
        &mut self,
        bytes: &[u8],
        counters: &mut PipelineCounters,
        mut out: impl FnMut(Decoded),
    ) {
        counters.bytes += bytes.len() as u64;
        let legacy_mote = self.legacy_mote;
        self.decoder.push(bytes, |event| {
            if event.is_gateway_frame() {
                counters.frames += 1;
            }
            match event {
                Event::Gateway(_) => counters.unknown_frames += 1,
                Event::GatewayCrcError => counters.crc_errors += 1,
                Event::GatewayFramingError(_) => counters.framing_errors += 1,
                Event::RadioError { .. } | Event::Unaddressed { .. } => counters.radio_errors += 1,
                Event::Legacy { .. } | Event::LegacyImu { .. } => {
                    file(legacy_mote, &event, counters, &mut out);
                }
                Event::Frame { sender, .. }
                | Event::Report { sender, .. }
                | Event::Imu { sender, .. }
                | Event::StationInfo { sender, .. }
                | Event::UnknownRecord { sender, .. }
                | Event::RecordError { sender, .. } => {
                    // The records of a frame without a source address are not filed: the frame
                    // counted once, as a radio error.
                    if let Some(mote) = mote_of(&sender) {
                        file(mote, &event, counters, &mut out);
                    }
                }
            }
        });
    }
}

/// Counts and passes on one item of `mote`.
fn file(
    mote: MoteId,
    event: &Event<'_>,
    counters: &mut PipelineCounters,
    out: &mut impl FnMut(Decoded),
) {
    if let Some(sweep) = event.sweep() {
        counters.decoded_reports += 1;
        return out(Decoded::Report {
            mote,
            lighthouse: sweep.lighthouse,
            axis: sweep.axis,
            sync_ticks: sweep.sync_ticks,
            sweep_ticks: sweep.sweep_ticks,
        });
    }
    match *event {
        Event::Frame { sender, .. } => out(Decoded::Frame {
            mote,
            seq: sender.seq,
        }),
        Event::Imu { .. } | Event::LegacyImu { .. } => {
            counters.imu_records += 1;
            out(Decoded::Imu);
        }
        Event::StationInfo { info, .. } => {
            counters.station_info_received += 1;
            out(Decoded::StationInfo { mote, info });
        }
        Event::UnknownRecord { .. } => counters.unknown_records += 1,
        // A truncated record ends the payload (nothing of the frame follows it); after a record
        // too short for its type, or an info block of another version, the frame's other
        // records still come.
        Event::RecordError { .. } => counters.radio_errors += 1,
        _ => {}
    }
}
