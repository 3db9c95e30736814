//! The host's receive chain in one place: serial bytes from an OpenMote gateway (any chunking) ->
//! HDLC frames ([`StreamDecoder`]) -> 802.15.4 frames ([`RadioFrame::parse`]) -> typed [`Event`]s.
//!
//! Every good and bad piece of the stream becomes one event, in stream order; the decoder keeps
//! no counters (a caller counts what it wants from the events). Events borrow the decoder's
//! frame buffer, so a tool can still print a frame's bytes.
//!
//! Per good gateway frame there is exactly one *frame-level* event ([`Event::is_gateway_frame`]):
//! [`Event::Gateway`] for frames that carry no radio packet, else one of [`Event::RadioError`],
//! [`Event::Legacy`], [`Event::LegacyImu`], [`Event::Frame`], [`Event::Unaddressed`] and
//! [`Event::SecurityError`]. A secured frame ([`crate::security`]) is checked with its sender's
//! key from the [`Keys`] given to [`Decoder::push_with_keys`]: only a frame whose MIC checks out
//! gives [`Event::Frame`] (its [`Sender::frame_counter`] set, for the caller's replay check) and
//! records. The
//! record-level events of a framed 802.15.4 frame follow its [`Event::Frame`] (or
//! [`Event::Unaddressed`]) before the next frame-level event.

use crate::gateway::{GatewayFrame, SnifferFrame, StreamDecoder};
use crate::legacy::{LegacyImuRepr, LegacyRepr};
use crate::mac::Address;
use crate::radio::{FcsMode, RadioFrame};
use crate::report::{ImuRepr, Payload, Record, ReportRepr, StationInfoRepr};
use crate::security::{self, Key};
use crate::{Axis, Error};

/// The keys a receiver knows: an AES-128 key per mote, by its EUI-64 (key identifier mode 0: the
/// key is implicit in the source address).
pub trait Keys {
    /// The key of the mote with this EUI-64.
    fn key(&self, source: u64) -> Option<&Key>;
}

/// A receiver without keys: every secured frame is [`SecurityReject::UnknownKey`].
#[derive(Debug, Clone, Copy, Default)]
pub struct NoKeys;

impl Keys for NoKeys {
    fn key(&self, _source: u64) -> Option<&Key> {
        None
    }
}

/// Why a secured frame was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SecurityReject {
    /// No key for its source address (or a source that is not an EUI-64).
    UnknownKey,
    /// Its MIC does not match: forged, corrupted, or sent with another key.
    BadMic,
}

/// Who sent a framed 802.15.4 frame, and its sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Sender {
    /// The frame's source address ([`Address::Absent`] for the records of an
    /// [`Event::Unaddressed`] frame).
    pub address: Address,
    /// Its 802.15.4 sequence number (`None` when the frame suppresses it).
    pub seq: Option<u8>,
    /// The frame counter of a secured frame whose MIC checked out (`None`: an unsecured frame).
    /// The caller accepts a counter only above the last it accepted from this sender.
    pub frame_counter: Option<u32>,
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
    /// A secured frame that was dropped: no key for its sender, or a bad MIC. Nothing of it is
    /// trusted, not even its sender (`sender` is what the frame claims).
    SecurityError {
        /// The sniffer frame that carried it.
        sniffed: SnifferFrame<'a>,
        /// The claimed source and sequence number.
        sender: Sender,
        /// Why it was dropped.
        reason: SecurityReject,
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
                | Event::SecurityError { .. }
        )
    }

    /// The sniffer frame of a frame-level event that carried a radio packet.
    pub const fn sniffed(&self) -> Option<SnifferFrame<'a>> {
        match *self {
            Event::RadioError { sniffed, .. }
            | Event::Legacy { sniffed, .. }
            | Event::LegacyImu { sniffed, .. }
            | Event::Frame { sniffed, .. }
            | Event::Unaddressed { sniffed, .. }
            | Event::SecurityError { sniffed, .. } => Some(sniffed),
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
    /// A secured frame is checked (and decrypted) here, not in the stream's buffer.
    scratch: [u8; crate::report::RADIO_MAX_PSDU],
}

impl Decoder {
    /// A decoder whose radio parser treats the 2 bytes after each MAC frame as `fcs` says
    /// (OpenWSN's sniffer leaves them stale: [`FcsMode::Ignore`]).
    pub const fn new(fcs: FcsMode) -> Self {
        Decoder {
            stream: StreamDecoder::new(),
            fcs,
            scratch: [0; crate::report::RADIO_MAX_PSDU],
        }
    }

    /// Feeds bytes (any chunking); `sink` gets every event, in stream order. Secured frames are
    /// [`SecurityReject::UnknownKey`] (see [`Self::push_with_keys`]).
    pub fn push(&mut self, bytes: &[u8], sink: impl FnMut(Event<'_>)) {
        self.push_with_keys(bytes, &NoKeys, sink);
    }

    /// [`Self::push`], checking secured frames with `keys`.
    pub fn push_with_keys(
        &mut self,
        bytes: &[u8],
        keys: &impl Keys,
        mut sink: impl FnMut(Event<'_>),
    ) {
        let fcs = self.fcs;
        let scratch = &mut self.scratch;
        self.stream.push(bytes, |frame| match frame {
            Ok(GatewayFrame::Sniffer(sniffed)) => {
                sniffed_events(sniffed, fcs, keys, scratch, &mut sink)
            }
            Ok(other) => sink(Event::Gateway(other)),
            Err(Error::BadChecksum) => sink(Event::GatewayCrcError),
            Err(error) => sink(Event::GatewayFramingError(error)),
        });
    }
    /// The events of one sniffed PSDU that arrived already unframed (a forwarded frame,
    /// `lighthouse_proto::forward`): the radio parser and the security check as [`Self::push`]
    /// runs them on a `'P'` frame, without the serial stream.
    pub fn push_sniffed(
        &mut self,
        sniffed: SnifferFrame<'_>,
        keys: &impl Keys,
        mut sink: impl FnMut(Event<'_>),
    ) {
        sniffed_events(sniffed, self.fcs, keys, &mut self.scratch, &mut sink);
    }
}

/// The events of one sniffed PSDU.
#[inline]
fn sniffed_events<'a>(
    sniffed: SnifferFrame<'a>,
    fcs: FcsMode,
    keys: &impl Keys,
    scratch: &mut [u8; crate::report::RADIO_MAX_PSDU],
    sink: &mut impl FnMut(Event<'a>),
) {
    let (mac, payload, frame_counter) = match RadioFrame::parse(sniffed.psdu, fcs) {
        Err(error) => return sink(Event::RadioError { sniffed, error }),
        Ok(RadioFrame::Legacy(report)) => return sink(Event::Legacy { sniffed, report }),
        Ok(RadioFrame::LegacyImu(imu)) => return sink(Event::LegacyImu { sniffed, imu }),
        Ok(RadioFrame::Framed { mac, payload }) => (mac, payload, None),
        Ok(RadioFrame::Secured {
            mac,
            aux,
            header_len,
            body,
        }) => {
            let claimed = Sender {
                address: mac.src_addr,
                seq: mac.sequence_number,
                frame_counter: None,
            };
            let reject = |reason| Event::SecurityError {
                sniffed,
                sender: claimed,
                reason,
            };
            let Address::Extended(source) = mac.src_addr else {
                return sink(reject(SecurityReject::UnknownKey));
            };
            let Some(key) = keys.key(source) else {
                return sink(reject(SecurityReject::UnknownKey));
            };
            // `parse` bounds a PSDU by the scratch buffer's size
            let Some(copy) = scratch.get_mut(..body.len()) else {
                return sink(Event::RadioError {
                    sniffed,
                    error: Error::TooLong,
                });
            };
            copy.copy_from_slice(body);
            let Ok(n) = security::unsecure(key, &aux, source, copy, header_len) else {
                return sink(reject(SecurityReject::BadMic));
            };
            match Payload::new_checked(&copy[header_len..header_len + n]) {
                Ok(payload) => (mac, payload, Some(aux.frame_counter)),
                Err(error) => return sink(Event::RadioError { sniffed, error }),
            }
        }
    };
    let sender = Sender {
        address: mac.src_addr,
        seq: mac.sequence_number,
        frame_counter,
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

/// The receiver's rule for secured and unsecured frames once their MICs are checked (802.15.4
/// replay protection): a secured frame is accepted only with a frame counter above the last one
/// accepted from its sender, an unsecured one only from a sender without a key (or from any
/// sender when `accept_unsecured`, for legacy motes). Apply it once per frame, at
/// [`Event::Frame`]. The last counters live as long as the guard (a key holder's entry is never
/// dropped: a mote that went quiet cannot come back with an old frame).
#[cfg(feature = "std")]
#[derive(Debug, Clone, Default)]
pub struct FrameGuard {
    last: std::collections::HashMap<u64, u32>,
    accept_unsecured: bool,
}

/// Why [`FrameGuard`] refused a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GuardReject {
    /// A frame counter not above the last accepted from this sender: a replay.
    Replayed,
    /// An unsecured frame with the address of a mote that has a key.
    Unsecured,
}

#[cfg(feature = "std")]
impl FrameGuard {
    /// A guard; `accept_unsecured` lets unsecured frames of keyed motes through.
    pub fn new(accept_unsecured: bool) -> FrameGuard {
        FrameGuard {
            last: std::collections::HashMap::new(),
            accept_unsecured,
        }
    }

    /// Whether the frame `sender` (of an [`Event::Frame`], its MIC checked) may be used; `keys`
    /// says which senders have a key. Accepting a secured frame records its counter.
    pub fn check(&mut self, sender: &Sender, keys: &impl Keys) -> Result<(), GuardReject> {
        let Address::Extended(address) = sender.address else {
            // short or absent source: no key can be filed for it (the nonce takes an EUI-64)
            return Ok(());
        };
        match sender.frame_counter {
            Some(counter) => {
                // the first accepted counter may be any value (a mote's build sets its start)
                if let Some(&last) = self.last.get(&address)
                    && counter <= last
                {
                    return Err(GuardReject::Replayed);
                }
                self.last.insert(address, counter);
                Ok(())
            }
            None if keys.key(address).is_some() && !self.accept_unsecured => {
                Err(GuardReject::Unsecured)
            }
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests;
