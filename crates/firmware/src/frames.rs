//! Reports to radio PSDUs with `lighthouse_proto`: our framed 802.15.4-2015 data frames (mote
//! EUI-64 as source, broadcast destination, sequence number, versioned TLV payload, FCS) and
//! the paper's 9-byte legacy packets (plus FCS).

use crate::config::{MAX_REPORTS_PER_FRAME, MoteConfig};
use crate::station::Report;
use lighthouse_proto::legacy::LegacyRepr;
use lighthouse_proto::mac;
use lighthouse_proto::radio::{self, framed};
use lighthouse_proto::report::{Record, ReportRepr};

/// How many reports fit in one framed PSDU with this mote's MAC header.
pub fn framed_capacity(config: &MoteConfig) -> usize {
    framed::reports_per_frame(&mac::Repr::broadcast_data(config.pan_id, config.address, 0))
}

fn record(report: &Report) -> Record {
    Record::Report(ReportRepr {
        lighthouse: report.lighthouse,
        axis: report.axis,
        sync_ticks: report.sync_ticks,
        sweep_ticks: report.sweep_ticks,
        ootx_bit: Some(report.ootx_bit),
    })
}

/// The paper's packet: sync and laser times (laser = sync + sweep, wrapping), no OOTX bit.
pub(crate) fn emit_legacy(report: &Report, buf: &mut [u8]) -> lighthouse_proto::Result<usize> {
    let repr = LegacyRepr {
        lighthouse: report.lighthouse,
        axis: report.axis,
        sync_ticks: report.sync_ticks,
        laser_ticks: report.sync_ticks.wrapping_add(report.sweep_ticks),
    };
    radio::emit_legacy(&repr, buf)
}

/// One framed PSDU carrying all `reports` (at most [`MAX_REPORTS_PER_FRAME`]).
pub(crate) fn emit_framed(
    config: &MoteConfig,
    sequence_number: u8,
    reports: &[Option<Report>],
    buf: &mut [u8],
) -> lighthouse_proto::Result<usize> {
    let placeholder = Record::Unknown { kind: 0 };
    let mut records = [placeholder; MAX_REPORTS_PER_FRAME];
    let mut n = 0;
    for (slot, report) in records.iter_mut().zip(reports.iter().flatten()) {
        *slot = record(report);
        n += 1;
    }
    let header = mac::Repr::broadcast_data(config.pan_id, config.address, sequence_number);
    framed::emit(&header, &records[..n], buf)
}

/// Test decoding, as the host does: `RadioFrame::parse` with the FCS checked.
#[cfg(test)]
pub(crate) fn decode_for_tests(
    frames: &[std::vec::Vec<u8>],
    address: u64,
) -> (std::vec::Vec<Report>, std::vec::Vec<u8>) {
    use lighthouse_proto::radio::{FcsMode, RadioFrame};
    let mut reports = std::vec::Vec::new();
    let mut seqs = std::vec::Vec::new();
    for psdu in frames {
        assert!(psdu.len() <= lighthouse_proto::report::RADIO_MAX_PSDU);
        match RadioFrame::parse(psdu, FcsMode::Check).expect("mote frames parse") {
            RadioFrame::Framed { mac, payload } => {
                assert_eq!(mac.src_addr, mac::Address::Extended(address));
                assert_eq!(mac.dst_addr, mac::Address::BROADCAST);
                assert_eq!(mac.frame_version, mac::FrameVersion::Ieee2015);
                seqs.push(mac.sequence_number.expect("sequence number"));
                let mut in_frame = 0;
                for rec in payload.records() {
                    match rec.expect("record parses") {
                        Record::Report(r) => {
                            in_frame += 1;
                            reports.push(Report {
                                lighthouse: r.lighthouse,
                                axis: r.axis,
                                sync_ticks: r.sync_ticks,
                                sweep_ticks: r.sweep_ticks,
                                ootx_bit: r.ootx_bit.expect("mote always sends the OOTX bit"),
                            });
                        }
                        other => panic!("unexpected record {other:?}"),
                    }
                }
                assert!((1..=MAX_REPORTS_PER_FRAME).contains(&in_frame));
            }
            other => panic!("expected a framed frame, got {other:?}"),
        }
    }
    (reports, seqs)
}

/// Test decoding of legacy PSDUs (the OOTX bit is not on air: reported as `false`).
#[cfg(test)]
pub(crate) fn decode_legacy_for_tests(frames: &[std::vec::Vec<u8>]) -> std::vec::Vec<Report> {
    use lighthouse_proto::radio::{FcsMode, RadioFrame};
    frames
        .iter()
        .map(|psdu| {
            assert_eq!(psdu.len(), 11);
            match RadioFrame::parse(psdu, FcsMode::Check).expect("legacy frames parse") {
                RadioFrame::Legacy(l) => Report {
                    lighthouse: l.lighthouse,
                    axis: l.axis,
                    sync_ticks: l.sync_ticks,
                    sweep_ticks: l.laser_ticks.wrapping_sub(l.sync_ticks),
                    ootx_bit: false,
                },
                other => panic!("expected a legacy frame, got {other:?}"),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use lighthouse_proto::Axis;

    #[test]
    fn framed_capacity_is_what_fits_in_127_bytes() {
        let config = MoteConfig::new(0x0102_0304_0506_0708, 10_000_000);
        // header 2 + 1 + 2 + 2 + 8 = 15, version 1, FCS 2: (127 - 18) / 12 = 9
        assert_eq!(framed_capacity(&config), 9);
        assert!(framed_capacity(&config) >= MAX_REPORTS_PER_FRAME);
        let report = Report {
            lighthouse: 1,
            axis: Axis::Elevation,
            sync_ticks: 0xDEAD_BEEF,
            sweep_ticks: 41_667,
            ootx_bit: true,
        };
        let mut buf = [0u8; 127];
        let reports = [Some(report); MAX_REPORTS_PER_FRAME];
        let n = emit_framed(&config, 200, &reports, &mut buf).expect("8 reports fit");
        assert_eq!(n, 18 + 12 * MAX_REPORTS_PER_FRAME);
        let (decoded, seqs) = decode_for_tests(&[buf[..n].to_vec()], config.address);
        assert_eq!(seqs, [200]);
        assert_eq!(decoded, [report; MAX_REPORTS_PER_FRAME]);
    }

    #[test]
    fn legacy_packet_bytes() {
        let report = Report {
            lighthouse: 1,
            axis: Axis::Azimuth,
            sync_ticks: 0x0403_0201,
            sweep_ticks: 0x10,
            ootx_bit: true,
        };
        let mut buf = [0u8; 16];
        assert_eq!(emit_legacy(&report, &mut buf), Ok(11));
        assert_eq!(&buf[..9], &[2, 1, 2, 3, 4, 0x11, 2, 3, 4]);
        let crc = mac::fcs::kermit(&buf[..9]).to_le_bytes();
        assert_eq!(&buf[9..11], &crc);
        assert!(emit_legacy(&report, &mut buf[..10]).is_err());
    }
}
