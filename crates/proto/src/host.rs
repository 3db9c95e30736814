//! The host's receive chain in one place: serial bytes from an OpenMote gateway (any chunking) ->
//! HDLC frames ([`StreamDecoder`]) -> 802.15.4 frames ([`RadioFrame::parse`]) -> typed [`Event`]s.
//!
//! Every good and bad piece of the stream becomes one event, in stream order; the decoder keeps
//! no counters (a caller counts what it wants from the events). Events borrow the decoder's
//! frame buffer, so a tool can still print a frame's bytes.
//!
//! Per good gateway frame there is exactly one *frame-level* event ([`Event::is_gateway_frame`]):
//! [`Event::Gateway`] for frames that carry no radio packet, else one of [`Event::RadioError`],
//! [`Event::Legacy`], [`Event::LegacyImu`], [`Event::Frame`] and [`Event::Unaddressed`]. The
//! record-level events of a framed 802.15.4 frame follow its [`Event::Frame`] (or
//! [`Event::Unaddressed`]) before the next frame-level event.

use crate::gateway::{GatewayFrame, SnifferFrame, StreamDecoder};
use crate::legacy::{LegacyImuRepr, LegacyRepr};
use crate::mac::Address;
use crate::radio::{FcsMode, RadioFrame};
use crate::report::{ImuRepr, Record, ReportRepr, StationInfoRepr};
use crate::{Axis, Error};

/// Who sent a framed 802.15.4 frame, and its sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sender {
    /// The frame's source address ([`Address::Absent`] for the records of an
    /// [`Event::Unaddressed`] frame).
    pub address: Address,
    /// Its 802.15.4 sequence number (`None` when the frame suppresses it).
    pub seq: Option<u8>,
}

/// One item of the decoded stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event<'a> {
    /// A good gateway frame that carries no radio packet: status, data, log, or a frame type
    /// this crate does not know ([`GatewayFrame::Unknown`]). Never [`GatewayFrame::Sniffer`].
    Gateway(GatewayFrame<'a>),
    /// A gateway frame whose HDLC CRC did not match (skipped).
    GatewayCrcError,
    /// Any other gateway frame the serial layer refused: too long for the buffer, ending inside
    /// an escape, too short for its type (skipped).
    GatewayFramingError(Error),
    /// A sniffed PSDU that is no radio frame we know (bad FCS, truncated, not a data frame,
    /// unknown payload version...).
    RadioError {
        /// The sniffer frame that carried it.
        sniffed: SnifferFrame<'a>,
        /// Why the radio parser refused it.
        error: Error,
    },
    /// The paper's 9-byte legacy lighthouse packet. It carries no address: the caller maps it to
    /// the mote it has configured for the gateway.
    Legacy {
        /// The sniffer frame that carried it.
        sniffed: SnifferFrame<'a>,
        /// The packet.
        report: LegacyRepr,
    },
    /// The paper's 17-byte legacy IMU packet.
    LegacyImu {
        /// The sniffer frame that carried it.
        sniffed: SnifferFrame<'a>,
        /// The packet.
        imu: LegacyImuRepr,
    },
    /// The start of a framed 802.15.4 frame: its record events follow.
    Frame {
        /// The sniffer frame that carried it.
        sniffed: SnifferFrame<'a>,
        /// Its source (never [`Address::Absent`]) and sequence number.
        sender: Sender,
    },
    /// A framed 802.15.4 frame without a source address: an error for a receiver that files
    /// records by sender. Its record events follow anyway (with [`Address::Absent`]), for a
    /// tool that shows them.
    Unaddressed {
        /// The sniffer frame that carried it.
        sniffed: SnifferFrame<'a>,
        /// Its sequence number.
        seq: Option<u8>,
    },
    /// A report record of a framed frame.
    Report {
        /// The frame's sender.
        sender: Sender,
        /// The report.
        report: ReportRepr,
    },
    /// An IMU record of a framed frame.
    Imu {
        /// The frame's sender.
        sender: Sender,
        /// The sample.
        imu: ImuRepr,
    },
    /// A base station's info block, as the sending mote decoded it from the station's OOTX
    /// frames.
    StationInfo {
        /// The frame's sender.
        sender: Sender,
        /// The block, with the lighthouse index the mote gave it.
        info: StationInfoRepr,
    },
    /// A record of a type this crate does not know (skipped).
    UnknownRecord {
        /// The frame's sender.
        sender: Sender,
        /// Its type byte.
        kind: u8,
    },
    /// A record that does not parse. [`Error::Truncated`] (a record header running past the
    /// payload's end) is the frame's last record event; after any other error (a value too
    /// short for its type, a station-info block of another version) the next records follow.
    RecordError {
        /// The frame's sender.
        sender: Sender,
        /// Why the record was refused.
        error: Error,
    },
}

/// Where a sweep report came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// A framed frame from this address ([`Address::Absent`] if the frame had none).
    Mote(Address),
    /// A legacy packet, which names no mote.
    Legacy,
}

/// One lighthouse sweep, from a framed report record or a legacy packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sweep {
    /// Who measured it.
    pub source: Source,
    /// Lighthouse index as sent (0 = A).
    pub lighthouse: u8,
    /// Which sweep.
    pub axis: Axis,
    /// Mote ticks of the sync pulse (u32, wraps).
    pub sync_ticks: u32,
    /// Ticks from sync to laser.
    pub sweep_ticks: u32,
}

impl<'a> Event<'a> {
    /// Whether this is the one frame-level event of a good gateway frame (see the module docs).
    pub const fn is_gateway_frame(&self) -> bool {
        matches!(
            self,
            Event::Gateway(_)
                | Event::RadioError { .. }
                | Event::Legacy { .. }
                | Event::LegacyImu { .. }
                | Event::Frame { .. }
                | Event::Unaddressed { .. }
        )
    }

    /// The sniffer frame of a frame-level event that carried a radio packet.
    pub const fn sniffed(&self) -> Option<SnifferFrame<'a>> {
        match *self {
            Event::RadioError { sniffed, .. }
            | Event::Legacy { sniffed, .. }
            | Event::LegacyImu { sniffed, .. }
            | Event::Frame { sniffed, .. }
            | Event::Unaddressed { sniffed, .. } => Some(sniffed),
            _ => None,
        }
    }

    /// The sweep of a report record or a legacy packet (legacy: `sweep = laser - sync`, wrapping).
    pub const fn sweep(&self) -> Option<Sweep> {
        match *self {
            Event::Report { sender, report } => Some(Sweep {
                source: Source::Mote(sender.address),
                lighthouse: report.lighthouse,
                axis: report.axis,
                sync_ticks: report.sync_ticks,
                sweep_ticks: report.sweep_ticks,
            }),
            Event::Legacy { report, .. } => Some(Sweep {
                source: Source::Legacy,
                lighthouse: report.lighthouse,
                axis: report.axis,
                sync_ticks: report.sync_ticks,
                sweep_ticks: report.sweep_ticks(),
            }),
            _ => None,
        }
    }
}

/// The decoder of one gateway's byte stream: [`StreamDecoder`] with its defaults (XON/XOFF on,
/// 256-byte frames), then the radio parser with `fcs`. No allocation, never panics.
#[derive(Debug, Clone)]
pub struct Decoder {
    stream: StreamDecoder,
    fcs: FcsMode,
}

impl Decoder {
    /// A decoder whose radio parser treats the 2 bytes after each MAC frame as `fcs` says
    /// (OpenWSN's sniffer leaves them stale: [`FcsMode::Ignore`]).
    pub const fn new(fcs: FcsMode) -> Self {
        Decoder {
            stream: StreamDecoder::new(),
            fcs,
        }
    }

    /// Feeds bytes (any chunking); `sink` gets every event, in stream order.
    pub fn push(&mut self, bytes: &[u8], mut sink: impl FnMut(Event<'_>)) {
        let fcs = self.fcs;
        self.stream.push(bytes, |frame| match frame {
            Ok(GatewayFrame::Sniffer(sniffed)) => sniffed_events(sniffed, fcs, &mut sink),
            Ok(other) => sink(Event::Gateway(other)),
            Err(Error::BadChecksum) => sink(Event::GatewayCrcError),
            Err(error) => sink(Event::GatewayFramingError(error)),
        });
    }
}

/// The events of one sniffed PSDU.
#[inline]
fn sniffed_events<'a>(sniffed: SnifferFrame<'a>, fcs: FcsMode, sink: &mut impl FnMut(Event<'a>)) {
    let (mac, payload) = match RadioFrame::parse(sniffed.psdu, fcs) {
        Err(error) => return sink(Event::RadioError { sniffed, error }),
        Ok(RadioFrame::Legacy(report)) => return sink(Event::Legacy { sniffed, report }),
        Ok(RadioFrame::LegacyImu(imu)) => return sink(Event::LegacyImu { sniffed, imu }),
        Ok(RadioFrame::Framed { mac, payload }) => (mac, payload),
    };
    let sender = Sender {
        address: mac.src_addr,
        seq: mac.sequence_number,
    };
    sink(match sender.address {
        Address::Absent => Event::Unaddressed {
            sniffed,
            seq: sender.seq,
        },
        _ => Event::Frame { sniffed, sender },
    });
    for record in payload.records() {
        sink(match record {
            Ok(Record::Report(report)) => Event::Report { sender, report },
            Ok(Record::Imu(imu)) => Event::Imu { sender, imu },
            Ok(Record::StationInfo(info)) => Event::StationInfo { sender, info },
            Ok(Record::Unknown { kind }) => Event::UnknownRecord { sender, kind },
            // `Records` ends after a truncated record itself.
            Err(error) => Event::RecordError { sender, error },
        });
    }
}

#[cfg(test)]
mod tests;
