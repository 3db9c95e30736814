//! The OpenMote gateway's serial link (OpenWSN conventions): XON/XOFF escaping, HDLC framing with
//! CRC-16/X-25, OpenWSN frame types and the `'P'` sniffer frame; a streaming decoder and the encoder.
//!
//! Byte conventions (openwsn-fw `openserial.c`, openvisualizer `moteprobe.py` / `openhdlc.py`;
//! FACTS.md §4):
//! - HDLC: frame = `0x7E`, escaped(`type, body.., fcs_lo, fcs_hi`), `0x7E`. Inside, `0x7E` and
//!   `0x7D` are sent as `0x7D, b ^ 0x20`. FCS = CRC-16/X-25 (`crc::CRC_16_IBM_SDLC`: init 0xFFFF,
//!   reflected, complemented) over the unescaped type and body, sent little-endian; the CRC over
//!   body + FCS without the final complement is the good residue 0xF0B8.
//! - XON/XOFF, applied after HDLC escaping on the sender: `0x11`, `0x12`, `0x13` are sent as
//!   `0x12, b ^ 0x10`; a bare `0x11` (XON) or `0x13` (XOFF) is flow control and dropped.
//!   `0x7E` is never XON/XOFF-escaped, so flags are found in the raw stream.
//! - `'P'` sniffer frame body: the gateway's 16-bit address (2 bytes, big-endian as OpenWSN keeps
//!   `addr_16b`), the received MAC bytes including 2 trailing FCS slots, then the channel byte.
//!
//! The decoder never allocates: frames are unescaped into a fixed `[u8; N]` buffer and handed to
//! a callback; a frame longer than `N` is reported as [`Error::TooLong`] and skipped.

use crate::radio::{FcsMode, RadioFrame};
use crate::{Error, Hex, Result};

/// HDLC flag byte.
pub const HDLC_FLAG: u8 = 0x7E;
/// HDLC escape byte.
pub const HDLC_ESCAPE: u8 = 0x7D;
/// XOR mask of an HDLC-escaped byte.
pub const HDLC_ESCAPE_MASK: u8 = 0x20;
/// CRC-16/X-25 residue of a good frame (CRC register over body + FCS, before the final complement).
pub const HDLC_GOOD_RESIDUE: u16 = 0xF0B8;
/// XON flow-control byte.
pub const XON: u8 = 0x11;
/// XOFF flow-control byte.
pub const XOFF: u8 = 0x13;
/// XON/XOFF escape byte.
pub const XONXOFF_ESCAPE: u8 = 0x12;
/// XOR mask of an XON/XOFF-escaped byte.
pub const XONXOFF_MASK: u8 = 0x10;
/// Default bound of an unescaped frame (type + body + FCS) in [`StreamDecoder`].
pub const DEFAULT_MAX_FRAME: usize = 256;

/// OpenWSN serial frame type bytes (mote -> PC).
pub mod kind {
    /// Sniffed 802.15.4 packet.
    pub const SNIFFER: u8 = b'P';
    /// Data.
    pub const DATA: u8 = b'D';
    /// Status.
    pub const STATUS: u8 = b'S';
    /// Log, verbose.
    pub const VERBOSE: u8 = b'V';
    /// Log, info.
    pub const INFO: u8 = b'I';
    /// Log, warning.
    pub const WARNING: u8 = b'W';
    /// Log, success.
    pub const SUCCESS: u8 = b'U';
    /// Log, error.
    pub const ERROR: u8 = b'E';
    /// Log, critical.
    pub const CRITICAL: u8 = b'C';
    /// printf text.
    pub const PRINTF: u8 = b'F';
}

const X25: crc::Crc<u16, crc::Table<16>> =
    crc::Crc::<u16, crc::Table<16>>::new(&crc::CRC_16_IBM_SDLC);

/// CRC-16/X-25 of `data` (the value sent as the HDLC FCS, little-endian).
pub fn fcs16(data: &[u8]) -> u16 {
    X25.checksum(data)
}

/// A sniffed radio packet as the OpenWSN sniffer forwards it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SnifferFrame<'a> {
    /// The gateway's 16-bit address.
    pub gateway_addr: u16,
    /// The MAC bytes including the 2 trailing FCS slots (stale in OpenWSN's sniffer, FACTS.md §4).
    pub psdu: &'a [u8],
    /// The radio channel (11..=26).
    pub channel: u8,
}

impl<'a> SnifferFrame<'a> {
    /// Parse the body of a `'P'` frame (after the type byte).
    pub fn parse(body: &'a [u8]) -> Result<SnifferFrame<'a>> {
        // addr16 + 2 FCS slots + channel at least
        if body.len() < 2 + 2 + 1 {
            return Err(Error::Truncated);
        }
        let (channel, rest) = body.split_last().ok_or(Error::Truncated)?;
        Ok(SnifferFrame {
            gateway_addr: u16::from_be_bytes([rest[0], rest[1]]),
            psdu: &rest[2..],
            channel: *channel,
        })
    }

    /// Decode the sniffed PSDU (see [`RadioFrame::parse`]; OpenWSN's sniffer needs `Ignore`).
    pub fn radio_frame(&self, fcs: FcsMode) -> Result<RadioFrame<'a>> {
        RadioFrame::parse(self.psdu, fcs)
    }

    /// The 2 trailing slots read as a CC2538 RX FIFO status: `(rssi_dbm_raw, crc_ok, correlation)`
    /// (byte n-2 = RSSI as i8, byte n-1 = CRC_OK in bit 7 | correlation in bits 6:0). Only
    /// meaningful for a gateway that forwards the FIFO as-is; OpenWSN's sniffer leaves them stale.
    pub fn cc2538_status(&self) -> Option<(i8, bool, u8)> {
        match *self.psdu {
            [.., rssi, status] => Some((rssi as i8, status & 0x80 != 0, status & 0x7f)),
            _ => None,
        }
    }
}

/// One decoded serial frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GatewayFrame<'a> {
    /// `'P'`: a sniffed radio packet.
    Sniffer(SnifferFrame<'a>),
    /// `'D'`: data (body after the type byte).
    Data(&'a [u8]),
    /// `'S'`: status (body after the type byte).
    Status(&'a [u8]),
    /// `'V' 'I' 'W' 'U' 'E' 'C'` logs and `'F'` printf: `level` is the type byte, `text` the body.
    Log {
        /// The type byte.
        level: u8,
        /// The body after the type byte (OpenWSN puts the mote's addr16 first).
        text: &'a [u8],
    },
    /// Any other type byte.
    Unknown {
        /// The type byte.
        kind: u8,
        /// The body after it.
        body: &'a [u8],
    },
}

impl<'a> GatewayFrame<'a> {
    /// Interpret an unescaped, CRC-checked frame (type byte + body, FCS removed).
    pub fn parse(frame: &'a [u8]) -> Result<GatewayFrame<'a>> {
        let (&k, body) = frame.split_first().ok_or(Error::Truncated)?;
        Ok(match k {
            kind::SNIFFER => GatewayFrame::Sniffer(SnifferFrame::parse(body)?),
            kind::DATA => GatewayFrame::Data(body),
            kind::STATUS => GatewayFrame::Status(body),
            kind::VERBOSE
            | kind::INFO
            | kind::WARNING
            | kind::SUCCESS
            | kind::ERROR
            | kind::CRITICAL
            | kind::PRINTF => GatewayFrame::Log {
                level: k,
                text: body,
            },
            kind => GatewayFrame::Unknown { kind, body },
        })
    }
}

/// `sniffer ch=C psdu=HEX`, `data HEX`, `status HEX`, `log L TEXT` (the level byte as a
/// character, the text decoded lossily, trailing whitespace trimmed) or `unknown-frame type=0xKK
/// HEX`.
impl core::fmt::Display for GatewayFrame<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            GatewayFrame::Sniffer(s) => write!(f, "sniffer ch={} psdu={}", s.channel, Hex(s.psdu)),
            GatewayFrame::Data(body) => write!(f, "data {}", Hex(body)),
            GatewayFrame::Status(body) => write!(f, "status {}", Hex(body)),
            GatewayFrame::Log { level, text } => {
                write!(f, "log {} ", char::from(level))?;
                write_lossy_trimmed(f, text)
            }
            GatewayFrame::Unknown { kind, body } => {
                write!(f, "unknown-frame type=0x{kind:02x} {}", Hex(body))
            }
        }
    }
}

/// `text` as `String::from_utf8_lossy(text).trim_end()` would give it, without allocating.
fn write_lossy_trimmed(f: &mut core::fmt::Formatter<'_>, text: &[u8]) -> core::fmt::Result {
    use core::fmt::Write as _;
    let mut chunks = text.utf8_chunks().peekable();
    while let Some(chunk) = chunks.next() {
        let last = chunks.peek().is_none();
        if last && chunk.invalid().is_empty() {
            // only the end of the text can be trimmed: a replacement character is no whitespace
            return f.write_str(chunk.valid().trim_end());
        }
        f.write_str(chunk.valid())?;
        if !chunk.invalid().is_empty() {
            f.write_char(char::REPLACEMENT_CHARACTER)?;
        }
    }
    Ok(())
}

const fn special_table(xonxoff: bool) -> [bool; 256] {
    let mut t = [false; 256];
    t[HDLC_FLAG as usize] = true;
    t[HDLC_ESCAPE as usize] = true;
    if xonxoff {
        t[XON as usize] = true;
        t[XOFF as usize] = true;
        t[XONXOFF_ESCAPE as usize] = true;
    }
    t
}

/// Bytes the decoder must look at one by one (flag, escapes, flow control).
static SPECIAL_XONXOFF: [bool; 256] = special_table(true);
static SPECIAL_HDLC: [bool; 256] = special_table(false);

/// Counters of a [`StreamDecoder`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct DecoderStats {
    /// Raw bytes pushed in.
    pub bytes: u64,
    /// Good frames delivered (`Ok`, including `Unknown` ones).
    pub frames: u64,
    /// Frames with a bad FCS.
    pub crc_errors: u64,
    /// Frames longer than the decoder's buffer.
    pub too_long: u64,
    /// Good frames with an unknown type byte.
    pub unknown: u64,
    /// Frames too short for their type, or ending inside an escape.
    pub malformed: u64,
    /// Bytes discarded before the first flag.
    pub skipped: u64,
}

impl DecoderStats {
    /// Frames reported as `Err`.
    pub const fn errors(&self) -> u64 {
        self.crc_errors + self.too_long + self.malformed
    }
}

/// Streaming decoder of the gateway's byte stream: any chunking, resynchronises on every `0x7E`,
/// one `Err` per bad frame, never panics, bounded buffer of `N` unescaped bytes, no allocation.
#[derive(Debug, Clone)]
pub struct StreamDecoder<const N: usize = DEFAULT_MAX_FRAME> {
    buf: [u8; N],
    len: usize,
    synced: bool,
    overflow: bool,
    hdlc_escape: bool,
    xon_escape: bool,
    xonxoff: bool,
    stats: DecoderStats,
}

impl StreamDecoder<DEFAULT_MAX_FRAME> {
    /// A decoder with the default bound and XON/XOFF unescaping on.
    pub const fn new() -> Self {
        Self::with_capacity()
    }
}

impl Default for StreamDecoder<DEFAULT_MAX_FRAME> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> StreamDecoder<N> {
    /// A decoder whose frames (unescaped type + body + FCS) may be up to `N` bytes.
    pub const fn with_capacity() -> Self {
        StreamDecoder {
            buf: [0; N],
            len: 0,
            synced: false,
            overflow: false,
            hdlc_escape: false,
            xon_escape: false,
            xonxoff: true,
            stats: DecoderStats {
                bytes: 0,
                frames: 0,
                crc_errors: 0,
                too_long: 0,
                unknown: 0,
                malformed: 0,
                skipped: 0,
            },
        }
    }

    /// Turn the XON/XOFF layer off (for a link that does not use it) or on (the default).
    pub fn set_xonxoff(&mut self, on: bool) {
        self.xonxoff = on;
    }

    /// The counters so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Feed raw bytes; `sink` gets every complete frame, good or bad, in order.
    pub fn push(&mut self, bytes: &[u8], mut sink: impl FnMut(Result<GatewayFrame<'_>>)) {
        self.stats.bytes += bytes.len() as u64;
        let mut rest = bytes;
        if !self.synced {
            match rest.iter().position(|&b| b == HDLC_FLAG) {
                Some(i) => {
                    self.stats.skipped += i as u64;
                    self.synced = true;
                    rest = &rest[i + 1..];
                }
                None => {
                    self.stats.skipped += rest.len() as u64;
                    return;
                }
            }
        }
        let special = if self.xonxoff {
            &SPECIAL_XONXOFF
        } else {
            &SPECIAL_HDLC
        };
        let mut i = 0;
        while i < rest.len() {
            if !self.xon_escape && !self.hdlc_escape {
                // fast path: copy a run of bytes that need no unescaping
                let run = rest[i..]
                    .iter()
                    .position(|&b| special[b as usize])
                    .unwrap_or(rest.len() - i);
                if run > 0 {
                    let take = run.min(N - self.len);
                    self.buf[self.len..self.len + take].copy_from_slice(&rest[i..i + take]);
                    self.len += take;
                    self.overflow |= take < run;
                    i += run;
                    continue;
                }
            }
            let b = rest[i];
            i += 1;
            if b == HDLC_FLAG {
                self.end_frame(&mut sink);
                continue;
            }
            let b = if self.xonxoff {
                if self.xon_escape {
                    self.xon_escape = false;
                    b ^ XONXOFF_MASK
                } else if b == XONXOFF_ESCAPE {
                    self.xon_escape = true;
                    continue;
                } else if b == XON || b == XOFF {
                    continue;
                } else {
                    b
                }
            } else {
                b
            };
            let b = if self.hdlc_escape {
                self.hdlc_escape = false;
                b ^ HDLC_ESCAPE_MASK
            } else if b == HDLC_ESCAPE {
                self.hdlc_escape = true;
                continue;
            } else {
                b
            };
            if self.len < N {
                self.buf[self.len] = b;
                self.len += 1;
            } else {
                self.overflow = true;
            }
        }
    }

    fn end_frame(&mut self, sink: &mut impl FnMut(Result<GatewayFrame<'_>>)) {
        let (len, overflow, escape) =
            (self.len, self.overflow, self.hdlc_escape || self.xon_escape);
        self.len = 0;
        self.overflow = false;
        self.hdlc_escape = false;
        self.xon_escape = false;
        if overflow {
            self.stats.too_long += 1;
            return sink(Err(Error::TooLong));
        }
        if len == 0 && !escape {
            // back-to-back flags (closing flag + opening flag): not a frame
            return;
        }
        if escape || len < 3 {
            self.stats.malformed += 1;
            return sink(Err(if escape {
                Error::Malformed
            } else {
                Error::Truncated
            }));
        }
        let frame = &self.buf[..len];
        let body = &frame[..len - 2];
        if fcs16(body).to_le_bytes() != [frame[len - 2], frame[len - 1]] {
            self.stats.crc_errors += 1;
            return sink(Err(Error::BadChecksum));
        }
        match GatewayFrame::parse(body) {
            Ok(f) => {
                self.stats.frames += 1;
                if matches!(f, GatewayFrame::Unknown { .. }) {
                    self.stats.unknown += 1;
                }
                sink(Ok(f))
            }
            Err(e) => {
                self.stats.malformed += 1;
                sink(Err(e))
            }
        }
    }
}

/// Writes escaped bytes into an output slice.
struct EscapeWriter<'o> {
    out: &'o mut [u8],
    at: usize,
    xonxoff: bool,
}

impl EscapeWriter<'_> {
    fn raw(&mut self, b: u8) -> Result<()> {
        let slot = self.out.get_mut(self.at).ok_or(Error::BufferTooSmall)?;
        *slot = b;
        self.at += 1;
        Ok(())
    }

    fn xon(&mut self, b: u8) -> Result<()> {
        if self.xonxoff && (b == XON || b == XOFF || b == XONXOFF_ESCAPE) {
            self.raw(XONXOFF_ESCAPE)?;
            self.raw(b ^ XONXOFF_MASK)
        } else {
            self.raw(b)
        }
    }

    fn byte(&mut self, b: u8) -> Result<()> {
        if b == HDLC_FLAG || b == HDLC_ESCAPE {
            self.xon(HDLC_ESCAPE)?;
            self.xon(b ^ HDLC_ESCAPE_MASK)
        } else {
            self.xon(b)
        }
    }
}

/// Encode one frame `kind, parts...` as `0x7E, escaped(kind, parts, fcs), 0x7E`; returns the bytes
/// written. `xonxoff` adds the XON/XOFF layer (OpenWSN over a serial port does).
pub fn encode_frame(kind: u8, parts: &[&[u8]], xonxoff: bool, out: &mut [u8]) -> Result<usize> {
    let mut digest = X25.digest();
    digest.update(&[kind]);
    for p in parts {
        digest.update(p);
    }
    let fcs = digest.finalize().to_le_bytes();
    let mut w = EscapeWriter {
        out,
        at: 0,
        xonxoff,
    };
    w.raw(HDLC_FLAG)?;
    w.byte(kind)?;
    for p in parts {
        for &b in *p {
            w.byte(b)?;
        }
    }
    w.byte(fcs[0])?;
    w.byte(fcs[1])?;
    w.raw(HDLC_FLAG)?;
    Ok(w.at)
}

/// The largest encoding of a frame with `body_len` body bytes (every byte escaped).
pub const fn max_encoded_len(body_len: usize) -> usize {
    2 + 2 * (1 + body_len + 2)
}

/// Encode a `'P'` sniffer frame (full escaped HDLC frame with XON/XOFF, both flags).
pub fn encode_sniffer(
    gateway_addr: u16,
    psdu: &[u8],
    channel: u8,
    out: &mut [u8],
) -> Result<usize> {
    encode_frame(
        kind::SNIFFER,
        &[&gateway_addr.to_be_bytes(), psdu, &[channel]],
        true,
        out,
    )
}

#[cfg(test)]
pub(crate) mod tests;
