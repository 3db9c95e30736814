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
        /// The frame counter of a secured frame whose MIC checked out (`None`: unsecured).
        frame_counter: Option<u32>,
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
    /// Secured frames are checked with `keys`.
    pub(crate) fn push(
        &mut self,
        bytes: &[u8],
        keys: &impl host::Keys,
        counters: &mut PipelineCounters,
        mut out: impl FnMut(Decoded),
    ) {
        counters.bytes += bytes.len() as u64;
        let legacy_mote = self.legacy_mote;
        self.decoder.push_with_keys(bytes, keys, |event| {
            on_event(event, legacy_mote, counters, &mut out)
        });
    }

    /// Feeds one forwarded radio frame (already out of its serial framing, checked by the
    /// forwarder): counted as one gateway frame, then decoded as [`Self::push`] decodes a `'P'`
    /// frame's PSDU.
    pub(crate) fn push_sniffed(
        &mut self,
        sniffed: lighthouse_proto::gateway::SnifferFrame<'_>,
        keys: &impl host::Keys,
        counters: &mut PipelineCounters,
        mut out: impl FnMut(Decoded),
    ) {
        let legacy_mote = self.legacy_mote;
        self.decoder.push_sniffed(sniffed, keys, |event| {
            on_event(event, legacy_mote, counters, &mut out)
        });
    }
}

/// Counts one event of the host decoder and passes on what the pipeline tracks.
#[inline]
fn on_event(
    event: Event<'_>,
    legacy_mote: MoteId,
    counters: &mut PipelineCounters,
    out: &mut impl FnMut(Decoded),
) {
    // The hot case first: a sweep report of a framed frame (counted as `file` would).
    if let Event::Report { sender, report } = event {
        if let Some(mote) = mote_of(&sender) {
            counters.decoded_reports += 1;
            out(Decoded::Report {
                mote,
                lighthouse: report.lighthouse,
                axis: report.axis,
                sync_ticks: report.sync_ticks,
                sweep_ticks: report.sweep_ticks,
            });
        }
        return;
    }
    if event.is_gateway_frame() {
        counters.frames += 1;
    }
    match event {
        Event::Gateway(_) => counters.unknown_frames += 1,
        Event::GatewayCrcError => counters.crc_errors += 1,
        Event::GatewayFramingError(_) => counters.framing_errors += 1,
        Event::RadioError { .. } | Event::Unaddressed { .. } => counters.radio_errors += 1,
        Event::SecurityError { reason, .. } => match reason {
            host::SecurityReject::UnknownKey => counters.security_unknown_key += 1,
            host::SecurityReject::BadMic => counters.security_bad_mic += 1,
        },
        Event::Legacy { .. } | Event::LegacyImu { .. } => {
            file(legacy_mote, &event, counters, out);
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
                file(mote, &event, counters, out);
            }
        }
    }
}

/// Counts and passes on one item of `mote`.
#[inline]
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
            frame_counter: sender.frame_counter,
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

#[cfg(test)]
mod tests {
    use super::*;
    use lighthouse_proto::legacy::{LegacyImuRepr, LegacyRepr};
    use lighthouse_proto::ootx::BaseStationInfo;
    use lighthouse_proto::report::{ImuRepr, KIND_IMU, KIND_REPORT, Record, ReportRepr};
    use lighthouse_proto::{gateway, mac, radio};

    const MOTE: u64 = 0x0123_4567_89AB_CDEF;
    const LEGACY_MOTE: MoteId = MoteId::Short(0x0042);

    fn sniffed(psdu: &[u8], wire: &mut Vec<u8>) {
        let mut buf = [0u8; 600];
        let n = gateway::encode_sniffer(1, psdu, 11, &mut buf).unwrap();
        wire.extend_from_slice(&buf[..n]);
    }

    /// A framed PSDU of `mac` whose payload (after the version byte) is `records`; stale FCS.
    fn framed(mac: &mac::Repr, records: &[u8]) -> Vec<u8> {
        let mut p = [0u8; 127];
        let h = mac.emit(&mut p).unwrap();
        let mut psdu = p[..h].to_vec();
        psdu.push(lighthouse_proto::report::PAYLOAD_VERSION);
        psdu.extend_from_slice(records);
        psdu.extend_from_slice(&[0, 0]);
        psdu
    }

    fn record(r: &Record) -> Vec<u8> {
        let mut b = [0u8; 64];
        let n = r.emit(&mut b).unwrap();
        b[..n].to_vec()
    }

    fn report(lighthouse: u8, sync_ticks: u32) -> ReportRepr {
        ReportRepr {
            lighthouse,
            axis: Axis::Azimuth,
            sync_ticks,
            sweep_ticks: 30_000,
            ootx_bit: None,
        }
    }

    /// A stream with one piece of every kind the counters tell apart.
    fn every_kind() -> Vec<u8> {
        let mut wire = Vec::new();
        let mut buf = [0u8; 64];
        let n = gateway::encode_frame(gateway::kind::INFO, &[b"log"], true, &mut buf).unwrap();
        wire.extend_from_slice(&buf[..n]);
        let n = gateway::encode_frame(gateway::kind::DATA, &[&[1, 2, 3]], true, &mut buf).unwrap();
        let mut bad_crc = buf[..n].to_vec();
        bad_crc[2] ^= 1;
        wire.extend(bad_crc);
        let n = gateway::encode_frame(gateway::kind::SNIFFER, &[&[0, 1]], true, &mut buf).unwrap();
        wire.extend_from_slice(&buf[..n]);
        let mut p = [0u8; 32];
        let legacy = LegacyRepr {
            lighthouse: 1,
            axis: Axis::Elevation,
            sync_ticks: 100,
            laser_ticks: 20_100,
        };
        let n = radio::emit_legacy(&legacy, &mut p).unwrap();
        sniffed(&p[..n], &mut wire);
        let imu = LegacyImuRepr {
            accel: [0; 3],
            gyro: [0; 3],
            ticks: 1,
        };
        let n = radio::emit_legacy_imu(&imu, &mut p).unwrap();
        sniffed(&p[..n], &mut wire);
        sniffed(&[0x41, 0x88, 0x00, 0x01], &mut wire); // no radio frame
        let mut records = record(&Record::Report(report(0, 10)));
        records.extend(record(&Record::Imu(ImuRepr {
            accel: [1, 2, 3],
            gyro: [4, 5, 6],
            ticks: 7,
        })));
        records.extend(record(&Record::StationInfo(StationInfoRepr {
            lighthouse: 0,
            info: BaseStationInfo {
                fw_version: 6,
                ..BaseStationInfo::default()
            },
        })));
        records.extend([0x7F, 0x00]); // unknown type
        records.extend([KIND_REPORT, 0x01, 0x00]); // too short: the next records still count
        records.extend(record(&Record::Report(report(1, 20))));
        records.extend([KIND_IMU, 0x10, 0x00]); // runs past the end
        sniffed(
            &framed(&mac::Repr::broadcast_data(0xCAFE, MOTE, 9), &records),
            &mut wire,
        );
        let anonymous = mac::Repr {
            src_addr: Address::Absent,
            ..mac::Repr::broadcast_data(0xCAFE, 0, 10)
        };
        sniffed(
            &framed(&anonymous, &record(&Record::Report(report(0, 30)))),
            &mut wire,
        );
        wire
    }

    #[test]
    fn every_piece_is_counted_once_in_any_chunking() {
        let wire = every_kind();
        for chunk in [wire.len(), 1, 7] {
            let mut decoder = GatewayDecoder::new(LEGACY_MOTE, false);
            let mut counters = PipelineCounters::default();
            let mut items = Vec::new();
            for piece in wire.chunks(chunk) {
                decoder.push(piece, &host::NoKeys, &mut counters, |d| items.push(d));
            }
            let expect = PipelineCounters {
                bytes: wire.len() as u64,
                // log, legacy, legacy IMU, the PSDU that is no radio frame, 2 framed
                frames: 6,
                crc_errors: 1,
                framing_errors: 1,
                unknown_frames: 1,
                // the PSDU, the short and the truncated record, the frame without a source
                radio_errors: 4,
                unknown_records: 1,
                decoded_reports: 3,
                imu_records: 2,
                station_info_received: 1,
                ..PipelineCounters::default()
            };
            assert_eq!(counters, expect, "chunk {chunk}");
            let mote = MoteId::Extended(MOTE);
            let kinds: Vec<String> = items
                .iter()
                .map(|d| match d {
                    Decoded::Report {
                        mote: m,
                        sync_ticks,
                        sweep_ticks,
                        ..
                    } => {
                        format!("report {m:?} {sync_ticks} {sweep_ticks}")
                    }
                    Decoded::Imu => "imu".into(),
                    Decoded::Frame { mote: m, seq, .. } => format!("frame {m:?} {seq:?}"),
                    Decoded::StationInfo { mote: m, info } => {
                        format!("station-info {m:?} {}", info.lighthouse)
                    }
                })
                .collect();
            assert_eq!(
                kinds,
                [
                    format!("report {LEGACY_MOTE:?} 100 20000"),
                    "imu".into(),
                    format!("frame {mote:?} Some(9)"),
                    format!("report {mote:?} 10 30000"),
                    "imu".into(),
                    format!("station-info {mote:?} 0"),
                    format!("report {mote:?} 20 30000"),
                ],
                "chunk {chunk}"
            );
        }
    }
}
