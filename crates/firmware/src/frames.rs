//! Reports to radio PSDUs with `lighthouse_proto`: our framed 802.15.4-2015 data frames (mote
//! EUI-64 as source, broadcast destination, sequence number, versioned TLV payload with reports
//! and due station-info blocks, FCS) and the paper's 9-byte legacy packets (plus FCS).

use crate::config::MoteConfig;
use crate::ootx::StationOotx;
use crate::station::Report;
use lighthouse_proto::legacy::LegacyRepr;
use lighthouse_proto::mac;
use lighthouse_proto::radio::{self, framed};
use lighthouse_proto::report::{KIND_STATION_INFO, ReportRepr};
#[cfg(test)]
use lighthouse_proto::report::{Record, StationInfoRepr};

/// How many reports fit in one framed PSDU with this mote's MAC header.
pub fn framed_capacity(config: &MoteConfig) -> usize {
    framed::reports_per_frame(&mac::Repr::broadcast_data(config.pan_id, config.address, 0))
}

fn record(report: &Report) -> ReportRepr {
    ReportRepr {
        lighthouse: report.lighthouse,
        axis: report.axis,
        sync_ticks: report.sync_ticks,
        sweep_ticks: report.sweep_ticks,
        ootx_bit: Some(report.ootx_bit),
    }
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

/// A built frame: its length and how many station-info records it carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Built {
    pub len: usize,
    pub infos: usize,
}

/// One framed PSDU carrying all `reports`, then as many due station-info blocks of `stations`
/// as fit (each is marked sent). `TooLong` if the reports do not all fit.
pub(crate) fn emit_framed(
    config: &MoteConfig,
    sequence_number: u8,
    reports: &[Option<Report>],
    stations: &mut [StationOotx],
    buf: &mut [u8],
) -> lighthouse_proto::Result<Built> {
    let header = mac::Repr::broadcast_data(config.pan_id, config.address, sequence_number);
    let mut w = framed::FrameWriter::new(&header, buf)?;
    for report in reports.iter().flatten() {
        w.push_report(&record(report))
            .map_err(|_| lighthouse_proto::Error::TooLong)?;
    }
    let mut infos = 0;
    for (lighthouse, station) in stations.iter_mut().enumerate() {
        let Some(bytes) = station.info_bytes().filter(|_| station.is_due()) else {
            continue;
        };
        // the payload as received (the host parses it): lighthouse index, then the block
        if w.push_raw(KIND_STATION_INFO, &[&[lighthouse as u8], bytes])
            .is_ok()
        {
            station.mark_sent();
            infos += 1;
        }
    }
    Ok(Built {
        len: w.finish()?,
        infos,
    })
}

/// Whether some station's info block waits to be sent.
pub(crate) fn any_due(stations: &[StationOotx]) -> bool {
    stations.iter().any(StationOotx::is_due)
}

/// Test decoding, as the host does: `RadioFrame::parse` with the FCS checked. Returns the
/// reports and the sequence numbers.
#[cfg(test)]
pub(crate) fn decode_for_tests(
    frames: &[std::vec::Vec<u8>],
    address: u64,
) -> (std::vec::Vec<Report>, std::vec::Vec<u8>) {
    let d = decode_all_for_tests(frames, address);
    (d.reports, d.seqs)
}

/// Everything the mote's framed frames carried.
#[cfg(test)]
#[derive(Debug, Default)]
pub(crate) struct DecodedFrames {
    pub reports: std::vec::Vec<Report>,
    pub seqs: std::vec::Vec<u8>,
    /// Station-info records with the index of the frame that carried them.
    pub infos: std::vec::Vec<(usize, StationInfoRepr)>,
}

/// [`decode_for_tests`] keeping the station-info records too.
#[cfg(test)]
pub(crate) fn decode_all_for_tests(frames: &[std::vec::Vec<u8>], address: u64) -> DecodedFrames {
    use crate::config::MAX_REPORTS_PER_FRAME;
    use lighthouse_proto::radio::{FcsMode, RadioFrame};
    let mut out = DecodedFrames::default();
    for (index, psdu) in frames.iter().enumerate() {
        assert!(psdu.len() <= lighthouse_proto::report::RADIO_MAX_PSDU);
        match RadioFrame::parse(psdu, FcsMode::Check).expect("mote frames parse") {
            RadioFrame::Framed { mac, payload } => {
                assert_eq!(mac.src_addr, mac::Address::Extended(address));
                assert_eq!(mac.dst_addr, mac::Address::BROADCAST);
                assert_eq!(mac.frame_version, mac::FrameVersion::Ieee2015);
                out.seqs.push(mac.sequence_number.expect("sequence number"));
                let (mut in_frame, mut infos) = (0, 0);
                for rec in payload.records() {
                    match rec.expect("record parses") {
                        Record::Report(r) => {
                            in_frame += 1;
                            out.reports.push(Report {
                                lighthouse: r.lighthouse,
                                axis: r.axis,
                                sync_ticks: r.sync_ticks,
                                sweep_ticks: r.sweep_ticks,
                                ootx_bit: r.ootx_bit.expect("mote always sends the OOTX bit"),
                            });
                        }
                        Record::StationInfo(s) => {
                            infos += 1;
                            out.infos.push((index, s));
                        }
                        other => panic!("unexpected record {other:?}"),
                    }
                }
                assert!(in_frame <= MAX_REPORTS_PER_FRAME);
                assert!(in_frame + infos > 0, "an empty frame");
            }
            other => panic!("expected a framed frame, got {other:?}"),
        }
    }
    out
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
    use crate::config::MAX_REPORTS_PER_FRAME;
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
        let built = emit_framed(&config, 200, &reports, &mut [], &mut buf).expect("8 reports fit");
        let n = built.len;
        assert_eq!(
            built,
            Built {
                len: 18 + 12 * MAX_REPORTS_PER_FRAME,
                infos: 0
            }
        );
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
