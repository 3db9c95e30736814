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
use crate::{Error, Result};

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
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    /// An owned copy of a decoded frame, for comparisons.
    #[derive(Debug, Clone, PartialEq, Eq)]
    pub(crate) enum Owned {
        Sniffer {
            addr: u16,
            psdu: Vec<u8>,
            channel: u8,
        },
        Other {
            kind: u8,
            body: Vec<u8>,
        },
        Err(Error),
    }

    pub(crate) fn own(r: Result<GatewayFrame<'_>>) -> Owned {
        match r {
            Ok(GatewayFrame::Sniffer(s)) => Owned::Sniffer {
                addr: s.gateway_addr,
                psdu: s.psdu.to_vec(),
                channel: s.channel,
            },
            Ok(GatewayFrame::Data(b)) => Owned::Other {
                kind: kind::DATA,
                body: b.to_vec(),
            },
            Ok(GatewayFrame::Status(b)) => Owned::Other {
                kind: kind::STATUS,
                body: b.to_vec(),
            },
            Ok(GatewayFrame::Log { level, text }) => Owned::Other {
                kind: level,
                body: text.to_vec(),
            },
            Ok(GatewayFrame::Unknown { kind, body }) => Owned::Other {
                kind,
                body: body.to_vec(),
            },
            Err(e) => Owned::Err(e),
        }
    }

    /// Decodes `stream` pushed in chunks cut at `cuts` (taken modulo the length, sorted).
    fn decode_chunked(stream: &[u8], cuts: &[usize]) -> (Vec<Owned>, StreamDecoder) {
        let mut cuts: Vec<usize> = cuts.iter().map(|c| c % (stream.len() + 1)).collect();
        cuts.sort_unstable();
        let mut d = StreamDecoder::new();
        let mut got = Vec::new();
        let mut last = 0;
        for c in cuts.into_iter().chain([stream.len()]) {
            d.push(&stream[last..c], |r| got.push(own(r)));
            last = c;
        }
        (got, d)
    }

    fn decode_all<const N: usize>(d: &mut StreamDecoder<N>, bytes: &[u8]) -> Vec<Owned> {
        let mut v = Vec::new();
        d.push(bytes, |r| v.push(own(r)));
        v
    }

    #[test]
    fn crc_x25_conventions() {
        // CRC-16/X-25 check value, and the good residue over data + LE FCS
        assert_eq!(fcs16(b"123456789"), 0x906E);
        let mut data = b"123456789".to_vec();
        data.extend_from_slice(&0x906Eu16.to_le_bytes());
        let raw = crc::Crc::<u16>::new(&crc::Algorithm {
            xorout: 0,
            ..crc::CRC_16_IBM_SDLC
        });
        assert_eq!(raw.checksum(&data), HDLC_GOOD_RESIDUE);
    }

    #[test]
    fn escapes_both_layers() {
        // data frame with body [0x7E, 0x7D, 0x11, 0x12, 0x13, 0x41]
        let body = [0x7E, 0x7D, 0x11, 0x12, 0x13, 0x41];
        let mut out = [0u8; 64];
        let n = encode_frame(kind::DATA, &[&body], true, &mut out).unwrap();
        let fcs = fcs16(&[b'D', 0x7E, 0x7D, 0x11, 0x12, 0x13, 0x41]).to_le_bytes();
        let mut want = std::vec![
            0x7E, b'D', 0x7D, 0x5E, 0x7D, 0x5D, 0x12, 0x01, 0x12, 0x02, 0x12, 0x03, 0x41
        ];
        for b in fcs {
            match b {
                0x7E | 0x7D => want.extend([0x7D, b ^ 0x20]),
                0x11..=0x13 => want.extend([0x12, b ^ 0x10]),
                b => want.push(b),
            }
        }
        want.push(0x7E);
        assert_eq!(&out[..n], &want[..]);
        let mut d = StreamDecoder::new();
        assert_eq!(
            decode_all(&mut d, &out[..n]),
            [Owned::Other {
                kind: b'D',
                body: body.to_vec()
            }]
        );
        assert_eq!(
            encode_frame(kind::DATA, &[&body], true, &mut out[..n - 1]),
            Err(Error::BufferTooSmall)
        );
    }

    #[test]
    fn flow_control_bytes_are_dropped() {
        let mut out = [0u8; 64];
        let n = encode_frame(kind::STATUS, &[&[1, 2, 3]], true, &mut out).unwrap();
        // insert bare XON / XOFF anywhere inside the frame
        let mut noisy = out[..2].to_vec();
        noisy.extend([XON, XOFF]);
        noisy.extend_from_slice(&out[2..n - 1]);
        noisy.push(XOFF);
        noisy.push(0x7E);
        let mut d = StreamDecoder::new();
        assert_eq!(
            decode_all(&mut d, &noisy),
            [Owned::Other {
                kind: b'S',
                body: std::vec![1, 2, 3]
            }]
        );
    }

    #[test]
    fn garbage_resync_and_counted_errors() {
        let mut good = [0u8; 64];
        let n = encode_sniffer(0x1234, &[0x41, 0x88, 0x00, 0x00], 20, &mut good).unwrap();
        let mut stream = std::vec![0x55, 0xAA, 0x01]; // before first flag: skipped
        stream.extend_from_slice(&good[..n]);
        stream.extend([0x99, 0x98, 0x97, 0x96]); // garbage between frames: one CRC error
        stream.extend_from_slice(&good[..n]);
        let mut corrupt = good[..n].to_vec();
        corrupt[3] ^= 0x01;
        stream.extend_from_slice(&corrupt); // bad CRC
        stream.extend([0x7E, 0x7D, 0x7E]); // ends inside an escape: malformed
        stream.extend([0x7E, 0x44, 0x7E]); // 1 byte: truncated
        stream.extend_from_slice(&good[..n]);
        let mut d = StreamDecoder::new();
        let v = decode_all(&mut d, &stream);
        let s = Owned::Sniffer {
            addr: 0x1234,
            psdu: std::vec![0x41, 0x88, 0, 0],
            channel: 20,
        };
        assert_eq!(
            v,
            [
                s.clone(),
                Owned::Err(Error::BadChecksum),
                s.clone(),
                Owned::Err(Error::BadChecksum),
                Owned::Err(Error::Malformed),
                Owned::Err(Error::Truncated),
                s
            ]
        );
        let st = d.stats();
        assert_eq!(st.frames, 3);
        assert_eq!(st.crc_errors, 2);
        assert_eq!(st.malformed, 2);
        assert_eq!(st.skipped, 3);
        assert_eq!(st.bytes, stream.len() as u64);
    }

    #[test]
    fn too_long_is_bounded_and_recovers() {
        let mut d: StreamDecoder<16> = StreamDecoder::with_capacity();
        let mut out = [0u8; 128];
        let n = encode_frame(kind::DATA, &[&[0u8; 40]], true, &mut out).unwrap();
        let m = encode_frame(kind::DATA, &[&[9u8; 5]], true, &mut out[n..]).unwrap();
        let v = decode_all(&mut d, &out[..n + m]);
        assert_eq!(
            v,
            [
                Owned::Err(Error::TooLong),
                Owned::Other {
                    kind: b'D',
                    body: std::vec![9; 5]
                }
            ]
        );
        assert_eq!(d.stats().too_long, 1);
    }

    #[test]
    fn sniffer_too_short_and_unknown_type() {
        let mut out = [0u8; 64];
        let n = encode_frame(kind::SNIFFER, &[&[1, 2, 3]], true, &mut out).unwrap();
        let m = encode_frame(b'Z', &[&[7]], true, &mut out[n..]).unwrap();
        let mut d = StreamDecoder::new();
        let v = decode_all(&mut d, &out[..n + m]);
        assert_eq!(
            v,
            [
                Owned::Err(Error::Truncated),
                Owned::Other {
                    kind: b'Z',
                    body: std::vec![7]
                }
            ]
        );
        assert_eq!((d.stats().unknown, d.stats().malformed), (1, 1));
    }

    #[test]
    fn cc2538_status_slots() {
        let psdu = [0x41, 0x88, 0xD6, 0x80 | 0x6A];
        let s = SnifferFrame {
            gateway_addr: 1,
            psdu: &psdu,
            channel: 11,
        };
        assert_eq!(s.cc2538_status(), Some((-42, true, 0x6A)));
        let s = SnifferFrame {
            gateway_addr: 1,
            psdu: &[0x05],
            channel: 11,
        };
        assert_eq!(s.cc2538_status(), None);
    }

    #[test]
    fn without_xonxoff_bytes_pass_through() {
        let mut out = [0u8; 64];
        let n = encode_frame(kind::DATA, &[&[0x11, 0x13, 0x12]], false, &mut out).unwrap();
        assert_eq!(&out[..5], &[0x7E, b'D', 0x11, 0x13, 0x12]);
        let mut d = StreamDecoder::new();
        d.set_xonxoff(false);
        assert_eq!(
            decode_all(&mut d, &out[..n]),
            [Owned::Other {
                kind: b'D',
                body: std::vec![0x11, 0x13, 0x12]
            }]
        );
    }

    fn frames() -> impl Strategy<Value = Vec<(u8, Vec<u8>)>> {
        proptest::collection::vec(
            (
                prop_oneof![Just(b'D'), Just(b'S'), Just(b'I'), Just(b'Q')],
                proptest::collection::vec(
                    prop_oneof![
                        any::<u8>(),
                        Just(0x7E),
                        Just(0x7D),
                        Just(0x11),
                        Just(0x12),
                        Just(0x13)
                    ],
                    0..80,
                ),
            ),
            0..8,
        )
    }

    proptest! {
        #[test]
        fn encode_decode_any_chunking(fs in frames(), cuts in proptest::collection::vec(any::<usize>(), 0..10)) {
            let mut stream = Vec::new();
            for (k, body) in &fs {
                let mut out = std::vec![0u8; max_encoded_len(body.len())];
                let n = encode_frame(*k, &[body], true, &mut out).unwrap();
                stream.extend_from_slice(&out[..n]);
            }
            let want: Vec<Owned> = fs.iter().map(|(k, b)| Owned::Other { kind: *k, body: b.clone() }).collect();
            let mut whole = StreamDecoder::new();
            prop_assert_eq!(&decode_all(&mut whole, &stream), &want);
            // random chunking gives the same frames
            let (got, d) = decode_chunked(&stream, &cuts);
            prop_assert_eq!(&got, &want);
            prop_assert_eq!(d.stats(), whole.stats());
        }

        #[test]
        fn sniffer_round_trip(addr: u16, psdu in proptest::collection::vec(any::<u8>(), 2..128), ch in 11u8..27) {
            let mut out = [0u8; 300];
            let n = encode_sniffer(addr, &psdu, ch, &mut out).unwrap();
            let mut d = StreamDecoder::new();
            prop_assert_eq!(decode_all(&mut d, &out[..n]), std::vec![Owned::Sniffer { addr, psdu, channel: ch }]);
        }

        #[test]
        fn garbage_and_frames_any_chunking(
            fs in frames(),
            garbage in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..30), 8),
            cuts in proptest::collection::vec(any::<usize>(), 0..10),
        ) {
            // garbage before, between and after good frames: chunking never changes the output,
            // and every good frame still comes out
            let mut stream = Vec::new();
            for (i, (k, body)) in fs.iter().enumerate() {
                stream.extend_from_slice(&garbage[i % 8]);
                let mut out = std::vec![0u8; max_encoded_len(body.len())];
                let n = encode_frame(*k, &[body], true, &mut out).unwrap();
                stream.extend_from_slice(&out[..n]);
            }
            stream.extend_from_slice(&garbage[7]);
            let mut whole = StreamDecoder::new();
            let all = decode_all(&mut whole, &stream);
            let good: Vec<Owned> = fs.iter().map(|(k, b)| Owned::Other { kind: *k, body: b.clone() }).collect();
            let oks: Vec<Owned> = all.iter().filter(|o| !matches!(o, Owned::Err(_))).cloned().collect();
            // garbage can only add frames (a garbage run that happens to carry a valid CRC), never lose one
            let mut it = oks.iter();
            for g in &good {
                prop_assert!(it.any(|o| o == g), "lost frame {:?}", g);
            }
            let (got, d) = decode_chunked(&stream, &cuts);
            prop_assert_eq!(&got, &all);
            prop_assert_eq!(d.stats(), whole.stats());
        }

        #[test]
        fn random_bytes_never_panic(chunks in proptest::collection::vec(proptest::collection::vec(
            prop_oneof![any::<u8>(), Just(0x7E), Just(0x7D), Just(0x12)], 0..300), 0..6)) {
            let mut d: StreamDecoder<64> = StreamDecoder::with_capacity();
            let mut oks = 0u64;
            let mut errs = 0u64;
            for c in &chunks {
                d.push(c, |r| if r.is_ok() { oks += 1 } else { errs += 1 });
            }
            let s = d.stats();
            prop_assert_eq!(s.frames, oks);
            prop_assert_eq!(s.errors(), errs);
        }
    }
}
