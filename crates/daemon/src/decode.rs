//! Gateway bytes -> sweep reports: the proto crate's HDLC stream decoder, then the 802.15.4
//! frame (framed form with the mote's address, or the paper's legacy 9-byte form mapped to the
//! gateway's configured mote id), then the reports and base-station info blocks inside. Every
//! bad piece is counted.
use lighthouse_proto::Axis;
use lighthouse_proto::gateway::{GatewayFrame, StreamDecoder};
use lighthouse_proto::mac::Address;
use lighthouse_proto::radio::{FcsMode, RadioFrame};
use lighthouse_proto::report::{Record, StationInfoRepr};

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
    stream: StreamDecoder,
    legacy_mote: MoteId,
    fcs: FcsMode,
}

impl GatewayDecoder {
    /// A decoder whose legacy frames belong to `legacy_mote`; `check_fcs` selects whether the
    /// two trailing MAC bytes are a real FCS (OpenWSN's sniffer leaves them stale).
    pub(crate) fn new(legacy_mote: MoteId, check_fcs: bool) -> Self {
        GatewayDecoder {
            stream: StreamDecoder::new(),
            legacy_mote,
            fcs: if check_fcs {
                FcsMode::Check
            } else {
                FcsMode::Ignore
            },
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
        let fcs = self.fcs;
        self.stream.push(bytes, |frame| match frame {
            Ok(GatewayFrame::Sniffer(sniffed)) => {
                counters.frames += 1;
                decode_psdu(sniffed.psdu, fcs, legacy_mote, counters, &mut out);
            }
            Ok(_) => {
                counters.frames += 1;
                counters.unknown_frames += 1;
            }
            Err(lighthouse_proto::Error::BadChecksum) => counters.crc_errors += 1,
            Err(_) => counters.framing_errors += 1,
        });
    }
}

/// Decodes one sniffed PSDU (MAC bytes including the two FCS slots).
fn decode_psdu(
    psdu: &[u8],
    fcs: FcsMode,
    legacy_mote: MoteId,
    counters: &mut PipelineCounters,
    out: &mut impl FnMut(Decoded),
) {
    match RadioFrame::parse(psdu, fcs) {
        Ok(RadioFrame::Legacy(legacy)) => {
            counters.decoded_reports += 1;
            out(Decoded::Report {
                mote: legacy_mote,
                lighthouse: legacy.lighthouse,
                axis: legacy.axis,
                sync_ticks: legacy.sync_ticks,
                sweep_ticks: legacy.laser_ticks.wrapping_sub(legacy.sync_ticks),
            });
        }
        Ok(RadioFrame::LegacyImu(_)) => {
            counters.imu_records += 1;
            out(Decoded::Imu);
        }
        Ok(RadioFrame::Framed { mac, payload }) => {
            let mote = match mac.src_addr {
                Address::Extended(a) => MoteId::Extended(a),
                Address::Short(a) => MoteId::Short(a),
                Address::Absent => {
                    counters.radio_errors += 1;
                    return;
                }
            };
            out(Decoded::Frame {
                mote,
                seq: mac.sequence_number,
            });
            for record in payload.records() {
                match record {
                    Ok(Record::Report(report)) => {
                        counters.decoded_reports += 1;
                        out(Decoded::Report {
                            mote,
                            lighthouse: report.lighthouse,
                            axis: report.axis,
                            sync_ticks: report.sync_ticks,
                            sweep_ticks: report.sweep_ticks,
                        });
                    }
                    Ok(Record::Imu(_)) => {
                        counters.imu_records += 1;
                        out(Decoded::Imu);
                    }
                    Ok(Record::StationInfo(info)) => {
                        counters.station_info_received += 1;
                        out(Decoded::StationInfo { mote, info });
                    }
                    Ok(Record::Unknown { .. }) => counters.unknown_records += 1,
                    Err(lighthouse_proto::Error::Truncated) => {
                        // A truncated record ends the payload: the rest cannot be framed.
                        counters.radio_errors += 1;
                        break;
                    }
                    // A record too short for its type, or an info block of another version: the
                    // records after it are still framed.
                    Err(_) => counters.radio_errors += 1,
                }
            }
        }
        Err(_) => counters.radio_errors += 1,
    }
}
