//! OOTX: the slow data channel of lighthouse v1 sync pulses (one bit per sync), its frame
//! assembler and encoder, and the base-station info block it carries (factory calibration, float16).
//!
//! Bit stream (nairol/LighthouseRedox `docs/Light Emissions.md`, libsurvive `ootx_decoder.c`;
//! FACTS.md §2): a preamble of 17 zeros and a 1, then bytes sent MSB first: payload length u16 LE,
//! payload, a zero pad byte if the length is odd, CRC-32 (zlib, `CRC_32_ISO_HDLC`) of the unpadded
//! payload u32 LE. After every 16 data bits a stuffing 1 is sent (the preamble's 1 is the first),
//! so 17 zeros cannot occur inside a frame.

use crate::{Error, Result};

/// Largest payload the no-alloc assembler accepts (the v6 info block is 33 bytes).
pub const MAX_OOTX_PAYLOAD: usize = 64;
/// Length of the v6 base-station info block.
pub const INFO_V6_LEN: usize = 33;
/// Protocol version of the v6 info block (low 6 bits of `fw_version`).
pub const INFO_PROTOCOL_VERSION: u16 = 6;
/// Zero bits of the preamble (followed by a 1).
pub const PREAMBLE_ZEROS: u32 = 17;

const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
const FRAME_BUF: usize = 2 + MAX_OOTX_PAYLOAD + 4;

/// CRC-32 (zlib) as used by OOTX.
pub fn crc32(data: &[u8]) -> u32 {
    CRC32.checksum(data)
}

/// IEEE 754 binary16 bits to `f32` (exact: every half is representable; a NaN stays a NaN).
pub fn f16_to_f32(h: u16) -> f32 {
    half::f16::from_bits(h).to_f32()
}

/// `f32` to IEEE 754 binary16 bits, rounding to nearest even; overflow gives infinity, NaN stays NaN.
pub fn f32_to_f16(x: f32) -> u16 {
    half::f16::from_f32(x).to_bits()
}

/// A complete, CRC-checked OOTX frame (payload copied out; no allocation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OotxFrame {
    len: usize,
    data: [u8; MAX_OOTX_PAYLOAD],
    crc32: u32,
}

impl OotxFrame {
    /// The payload bytes (unpadded).
    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len]
    }

    /// The frame's CRC-32 (already checked).
    pub fn crc32(&self) -> u32 {
        self.crc32
    }

    /// Parse the payload as a [`BaseStationInfo`].
    pub fn info(&self) -> Result<BaseStationInfo> {
        BaseStationInfo::parse(self.payload())
    }
}

/// Bit-by-bit OOTX frame assembler. Feed it the data bit of each sync pulse of one base station.
#[derive(Debug, Clone)]
pub struct OotxDecoder {
    shift: u32,
    collecting: bool,
    bits_in_word: u8,
    cur: u8,
    bits_in_byte: u8,
    buf: [u8; FRAME_BUF],
    bytes: usize,
    need: usize,
}

impl Default for OotxDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl OotxDecoder {
    /// A decoder waiting for a preamble.
    pub const fn new() -> Self {
        OotxDecoder {
            shift: u32::MAX,
            collecting: false,
            bits_in_word: 0,
            cur: 0,
            bits_in_byte: 0,
            buf: [0; FRAME_BUF],
            bytes: 0,
            need: 2,
        }
    }

    /// Whether a preamble was seen and a frame is being assembled.
    pub fn in_frame(&self) -> bool {
        self.collecting
    }

    /// Feed one bit. Returns `Some(Ok(frame))` when a frame completes with a good CRC, and
    /// `Some(Err(_))` when the frame in progress is lost: a zero stuffing bit (`Malformed`), a length
    /// over [`MAX_OOTX_PAYLOAD`] (`TooLong`), a CRC mismatch (`BadChecksum`). Then it waits for the
    /// next preamble, which also restarts any frame in progress.
    pub fn push_bit(&mut self, bit: bool) -> Option<Result<OotxFrame>> {
        self.shift = (self.shift << 1) | bit as u32;
        if self.shift & 0x3_ffff == 1 {
            self.start();
            return None;
        }
        if !self.collecting {
            return None;
        }
        if self.bits_in_word == 16 {
            self.bits_in_word = 0;
            if !bit {
                self.collecting = false;
                return Some(Err(Error::Malformed));
            }
            return None;
        }
        self.bits_in_word += 1;
        self.cur = (self.cur << 1) | bit as u8;
        self.bits_in_byte += 1;
        if self.bits_in_byte < 8 {
            return None;
        }
        self.buf[self.bytes] = self.cur;
        self.bytes += 1;
        self.cur = 0;
        self.bits_in_byte = 0;
        if self.bytes == 2 {
            let len = u16::from_le_bytes([self.buf[0], self.buf[1]]) as usize;
            if len > MAX_OOTX_PAYLOAD {
                self.collecting = false;
                return Some(Err(Error::TooLong));
            }
            self.need = 2 + len + (len & 1) + 4;
        }
        if self.bytes < self.need {
            return None;
        }
        self.collecting = false;
        let len = u16::from_le_bytes([self.buf[0], self.buf[1]]) as usize;
        let padded = len + (len & 1);
        let c = &self.buf[2 + padded..2 + padded + 4];
        let got = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        let payload = &self.buf[2..2 + len];
        if crc32(payload) != got {
            return Some(Err(Error::BadChecksum));
        }
        let mut data = [0u8; MAX_OOTX_PAYLOAD];
        data[..len].copy_from_slice(payload);
        Some(Ok(OotxFrame {
            len,
            data,
            crc32: got,
        }))
    }

    fn start(&mut self) {
        self.collecting = true;
        self.bits_in_word = 0;
        self.cur = 0;
        self.bits_in_byte = 0;
        self.bytes = 0;
        self.need = 2;
    }
}

/// Yields the bits of one OOTX frame (preamble, length, payload, pad, CRC, stuffing bits), for the
/// simulator. An `Iterator<Item = bool>`; no allocation.
#[derive(Debug, Clone)]
pub struct OotxEncoder {
    buf: [u8; FRAME_BUF],
    nbytes: usize,
    pos: usize,
}

impl OotxEncoder {
    /// Frame `payload` (at most [`MAX_OOTX_PAYLOAD`] bytes, else `TooLong`).
    pub fn new(payload: &[u8]) -> Result<Self> {
        let len = payload.len();
        if len > MAX_OOTX_PAYLOAD {
            return Err(Error::TooLong);
        }
        let padded = len + (len & 1);
        let mut buf = [0u8; FRAME_BUF];
        buf[..2].copy_from_slice(&(len as u16).to_le_bytes());
        buf[2..2 + len].copy_from_slice(payload);
        buf[2 + padded..6 + padded].copy_from_slice(&crc32(payload).to_le_bytes());
        Ok(OotxEncoder {
            buf,
            nbytes: 6 + padded,
            pos: 0,
        })
    }

    /// Frame a base-station info block.
    pub fn for_info(info: &BaseStationInfo) -> Self {
        let mut p = [0u8; INFO_V6_LEN];
        info.emit(&mut p);
        // 33 <= MAX_OOTX_PAYLOAD: cannot fail
        Self::new(&p).unwrap_or(OotxEncoder {
            buf: [0; FRAME_BUF],
            nbytes: 0,
            pos: usize::MAX,
        })
    }

    /// Total number of bits of the frame.
    pub fn bit_len(&self) -> usize {
        let data_bits = self.nbytes * 8;
        PREAMBLE_ZEROS as usize + 1 + data_bits + data_bits / 16
    }
}

impl Iterator for OotxEncoder {
    type Item = bool;

    fn next(&mut self) -> Option<bool> {
        if self.pos >= self.bit_len() {
            return None;
        }
        let pos = self.pos;
        self.pos += 1;
        let pre = PREAMBLE_ZEROS as usize;
        if pos < pre {
            return Some(false);
        }
        if pos == pre {
            return Some(true);
        }
        let k = pos - pre - 1;
        let (word, within) = (k / 17, k % 17);
        if within == 16 {
            return Some(true);
        }
        let idx = word * 16 + within;
        Some(self.buf[idx / 8] & (0x80 >> (idx % 8)) != 0)
    }
}

/// Factory calibration of one rotor (radians / normalised units as the base station reports them).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RotorCalibration {
    /// Phase offset.
    pub phase: f32,
    /// Tilt.
    pub tilt: f32,
    /// Curve.
    pub curve: f32,
    /// Gibbous phase (normalised angle).
    pub gibphase: f32,
    /// Gibbous magnitude.
    pub gibmag: f32,
}

/// `phase:P,tilt:T,curve:C,gibphase:G,gibmag:M` (the float16 values as `f32`s).
impl core::fmt::Display for RotorCalibration {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "phase:{},tilt:{},curve:{},gibphase:{},gibmag:{}",
            self.phase, self.tilt, self.curve, self.gibphase, self.gibmag
        )
    }
}

/// The v6 base-station info block (33 bytes, little-endian; float16 calibration values).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseStationInfo {
    /// Firmware version (bits 15..6) and protocol version (bits 5..0).
    pub fw_version: u16,
    /// Unique base-station id.
    pub id: u32,
    /// Calibration of rotor 0 (azimuth) and rotor 1 (elevation).
    pub fcal: [RotorCalibration; 2],
    /// Lowest 8 bits of the rotor desynchronisation counter.
    pub sys_unlock_count: u8,
    /// Hardware version.
    pub hw_version: u8,
    /// Gravity direction seen by the base station's accelerometer.
    pub accel_dir: [i8; 3],
    /// Selected mode (0 = A, 1 = B, 2 = C).
    pub mode_current: u8,
    /// Fault flags (0 = none).
    pub sys_faults: u8,
}

/// Byte offsets of the v6 info block.
pub mod field {
    /// A byte range.
    pub type Field = core::ops::Range<usize>;
    /// fw_version u16.
    pub const FW_VERSION: Field = 0..2;
    /// id u32.
    pub const ID: Field = 2..6;
    /// phase rotor 0, rotor 1 (f16 each).
    pub const PHASE: usize = 6;
    /// tilt rotor 0, rotor 1.
    pub const TILT: usize = 10;
    /// sys_unlock_count u8.
    pub const UNLOCK_COUNT: usize = 14;
    /// hw_version u8.
    pub const HW_VERSION: usize = 15;
    /// curve rotor 0, rotor 1.
    pub const CURVE: usize = 16;
    /// accel_dir x, y, z (i8).
    pub const ACCEL_DIR: Field = 20..23;
    /// gibphase rotor 0, rotor 1.
    pub const GIBPHASE: usize = 23;
    /// gibmag rotor 0, rotor 1.
    pub const GIBMAG: usize = 27;
    /// mode_current u8.
    pub const MODE: usize = 31;
    /// sys_faults u8.
    pub const FAULTS: usize = 32;
}

impl BaseStationInfo {
    /// Protocol version (low 6 bits of `fw_version`).
    pub const fn protocol_version(&self) -> u16 {
        self.fw_version & 0x3f
    }

    /// Firmware version (high 10 bits of `fw_version`).
    pub const fn firmware_version(&self) -> u16 {
        self.fw_version >> 6
    }

    /// Parse a v6 block (extra trailing bytes are ignored). `Truncated` if shorter than 33 bytes,
    /// `UnknownVersion` if the protocol version is not 6.
    pub fn parse(payload: &[u8]) -> Result<BaseStationInfo> {
        let p = payload.get(..INFO_V6_LEN).ok_or(Error::Truncated)?;
        let h = |at: usize| f16_to_f32(u16::from_le_bytes([p[at], p[at + 1]]));
        let rotor = |r: usize| RotorCalibration {
            phase: h(field::PHASE + 2 * r),
            tilt: h(field::TILT + 2 * r),
            curve: h(field::CURVE + 2 * r),
            gibphase: h(field::GIBPHASE + 2 * r),
            gibmag: h(field::GIBMAG + 2 * r),
        };
        let info = BaseStationInfo {
            fw_version: u16::from_le_bytes([p[0], p[1]]),
            id: u32::from_le_bytes([p[2], p[3], p[4], p[5]]),
            fcal: [rotor(0), rotor(1)],
            sys_unlock_count: p[field::UNLOCK_COUNT],
            hw_version: p[field::HW_VERSION],
            accel_dir: [p[20] as i8, p[21] as i8, p[22] as i8],
            mode_current: p[field::MODE],
            sys_faults: p[field::FAULTS],
        };
        if info.protocol_version() != INFO_PROTOCOL_VERSION {
            return Err(Error::UnknownVersion(info.protocol_version() as u8));
        }
        Ok(info)
    }

    /// Bytes needed to emit.
    pub const fn buffer_len(&self) -> usize {
        INFO_V6_LEN
    }

    /// Write the 33-byte block (calibration values rounded to float16).
    pub fn emit(&self, out: &mut [u8; INFO_V6_LEN]) {
        out[field::FW_VERSION].copy_from_slice(&self.fw_version.to_le_bytes());
        out[field::ID].copy_from_slice(&self.id.to_le_bytes());
        let mut put =
            |at: usize, v: f32| out[at..at + 2].copy_from_slice(&f32_to_f16(v).to_le_bytes());
        for (r, c) in self.fcal.iter().enumerate() {
            put(field::PHASE + 2 * r, c.phase);
            put(field::TILT + 2 * r, c.tilt);
            put(field::CURVE + 2 * r, c.curve);
            put(field::GIBPHASE + 2 * r, c.gibphase);
            put(field::GIBMAG + 2 * r, c.gibmag);
        }
        out[field::UNLOCK_COUNT] = self.sys_unlock_count;
        out[field::HW_VERSION] = self.hw_version;
        for (i, a) in self.accel_dir.iter().enumerate() {
            out[field::ACCEL_DIR.start + i] = *a as u8;
        }
        out[field::MODE] = self.mode_current;
        out[field::FAULTS] = self.sys_faults;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    /// The hand-written conversion the crate used before `half`, kept as the reference:
    /// IEEE 754 binary16 bits to `f32` (exact: every half is representable).
    fn reference_f16_to_f32(h: u16) -> f32 {
        let sign = ((h as u32) & 0x8000) << 16;
        let exp = ((h >> 10) & 0x1f) as u32;
        let man = (h & 0x3ff) as u32;
        let bits = match exp {
            0 if man == 0 => sign,
            // subnormal: man * 2^-24, exact in f32
            0 => sign | (man as f32 * f32::from_bits(0x3380_0000)).to_bits(),
            0x1f => sign | 0x7f80_0000 | (man << 13),
            _ => sign | ((exp + 112) << 23) | (man << 13),
        };
        f32::from_bits(bits)
    }

    /// `f32` to IEEE 754 binary16 bits, rounding to nearest even; overflow gives infinity, NaN stays NaN.
    fn reference_f32_to_f16(x: f32) -> u16 {
        let b = x.to_bits();
        let sign = ((b >> 16) & 0x8000) as u16;
        let exp = ((b >> 23) & 0xff) as i32;
        let man = b & 0x7f_ffff;
        if exp == 0xff {
            return sign
                | 0x7c00
                | if man != 0 {
                    0x200 | (man >> 13) as u16
                } else {
                    0
                };
        }
        let e = exp - 127 + 15;
        if e >= 0x1f {
            return sign | 0x7c00;
        }
        let round =
            |q: u32, rem: u32, half: u32| q + u32::from(rem > half || (rem == half && q & 1 == 1));
        if e >= 1 {
            let v = ((e as u32) << 10) | (man >> 13);
            // a carry out of the mantissa correctly bumps the exponent (up to infinity)
            return sign | round(v, man & 0x1fff, 0x1000) as u16;
        }
        // subnormal half (or zero): value = q * 2^-24, q = M >> (14 - e) with the implicit bit
        let shift = (14 - e) as u32;
        if exp == 0 || shift > 24 {
            return sign;
        }
        let full = man | 0x80_0000;
        sign | round(full >> shift, full & ((1 << shift) - 1), 1 << (shift - 1)) as u16
    }

    #[test]
    fn f16_matches_the_reference_on_every_pattern() {
        for h in 0..=u16::MAX {
            let (got, want) = (f16_to_f32(h), reference_f16_to_f32(h));
            if want.is_nan() {
                // A NaN stays a NaN with its sign and payload (`half` also sets the f32 quiet bit).
                assert!(got.is_nan(), "{h:04x}");
                assert_eq!(got.to_bits() & !0x0040_0000, want.to_bits() & !0x0040_0000);
                assert_eq!(f32_to_f16(got), reference_f32_to_f16(want), "{h:04x}");
            } else {
                assert_eq!(got.to_bits(), want.to_bits(), "{h:04x}");
            }
        }
        // f32 -> f16 on values around every half (exact, ties, between) and the f32 specials.
        let mut probes = vec![
            0.0,
            -0.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
        ];
        probes.extend([
            f32::MAX,
            f32::MIN_POSITIVE,
            1e-30,
            65519.0,
            65520.0,
            70000.0,
        ]);
        probes.push(f32::from_bits(0x7f80_0001)); // a signalling NaN
        for h in 0..=u16::MAX {
            let f = reference_f16_to_f32(h);
            if !f.is_finite() {
                continue;
            }
            let bits = f.to_bits();
            probes.extend([
                f,
                f32::from_bits(bits + 1),
                f32::from_bits(bits.wrapping_sub(1)),
            ]);
            probes.extend([f32::from_bits(bits + 0x1000), f32::from_bits(bits | 0xfff)]);
        }
        for x in probes {
            assert_eq!(
                f32_to_f16(x),
                reference_f32_to_f16(x),
                "{x:e} ({:08x})",
                x.to_bits()
            );
        }
    }

    fn sample_info() -> BaseStationInfo {
        BaseStationInfo {
            fw_version: (436 << 6) | 6,
            id: 0xDEAD_BEEF,
            fcal: [
                RotorCalibration {
                    phase: 0.0512,
                    tilt: -0.0047,
                    curve: 0.0011,
                    gibphase: 1.25,
                    gibmag: -0.0063,
                },
                RotorCalibration {
                    phase: -0.0329,
                    tilt: 0.0021,
                    curve: -0.0008,
                    gibphase: 2.5,
                    gibmag: 0.0039,
                },
            ],
            sys_unlock_count: 3,
            hw_version: 9,
            accel_dir: [0, 127, -1],
            mode_current: 1,
            sys_faults: 0,
        }
    }

    #[test]
    fn f16_known_values() {
        assert_eq!(f32_to_f16(1.0), 0x3C00);
        assert_eq!(f32_to_f16(-2.0), 0xC000);
        assert_eq!(f32_to_f16(65504.0), 0x7BFF);
        assert_eq!(f32_to_f16(65520.0), 0x7C00); // rounds to infinity
        assert_eq!(f32_to_f16(f32::INFINITY), 0x7C00);
        assert_eq!(f32_to_f16(5.960_464_5e-8), 0x0001); // smallest subnormal
        assert_eq!(f32_to_f16(2.0e-8), 0x0000); // below half of it
        assert_eq!(f32_to_f16(6.103_515_6e-5), 0x0400); // smallest normal
        assert_eq!(f32_to_f16(1.0 + 1.0 / 2048.0), 0x3C00); // tie to even (down)
        assert_eq!(f32_to_f16(1.0 + 3.0 / 2048.0), 0x3C02); // tie to even (up)
        assert_eq!(f32_to_f16(-0.0), 0x8000);
        assert!(f16_to_f32(f32_to_f16(f32::NAN)).is_nan());
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
        assert_eq!(f16_to_f32(0x0001), 5.960_464_5e-8);
        assert_eq!(f16_to_f32(0xFC00), f32::NEG_INFINITY);
    }

    #[test]
    fn f16_all_patterns_round_trip() {
        for h in 0..=u16::MAX {
            let f = f16_to_f32(h);
            if f.is_nan() {
                assert!(f16_to_f32(f32_to_f16(f)).is_nan(), "{h:04x}");
            } else {
                assert_eq!(f32_to_f16(f), h, "{h:04x} -> {f}");
            }
        }
    }

    #[test]
    fn info_layout_bytes() {
        let info = sample_info();
        let mut b = [0u8; INFO_V6_LEN];
        info.emit(&mut b);
        assert_eq!(&b[0..6], &[0x06, 0x6D, 0xEF, 0xBE, 0xAD, 0xDE]); // 436<<6|6 = 0x6D06
        assert_eq!(u16::from_le_bytes([b[6], b[7]]), f32_to_f16(0.0512));
        assert_eq!(u16::from_le_bytes([b[8], b[9]]), f32_to_f16(-0.0329));
        assert_eq!(u16::from_le_bytes([b[10], b[11]]), f32_to_f16(-0.0047));
        assert_eq!((b[14], b[15]), (3, 9));
        assert_eq!(&b[20..23], &[0, 127, 0xFF]);
        assert_eq!(u16::from_le_bytes([b[23], b[24]]), 0x3D00); // 1.25
        assert_eq!(u16::from_le_bytes([b[25], b[26]]), 0x4100); // 2.5
        assert_eq!((b[31], b[32]), (1, 0));
        let back = BaseStationInfo::parse(&b).unwrap();
        assert_eq!(back.id, 0xDEAD_BEEF);
        assert_eq!(back.firmware_version(), 436);
        assert_eq!(back.fcal[0].gibphase, 1.25);
        assert!((back.fcal[1].phase - -0.0329).abs() < 2e-5);
        assert_eq!(back.accel_dir, [0, 127, -1]);
        assert_eq!(BaseStationInfo::parse(&b[..32]), Err(Error::Truncated));
        b[0] = 0x05;
        assert_eq!(BaseStationInfo::parse(&b), Err(Error::UnknownVersion(5)));
    }

    #[test]
    fn encoder_bit_layout() {
        // payload [0xA5]: bytes 01 00 | A5 00(pad) | crc32 LE
        let bits: Vec<bool> = OotxEncoder::new(&[0xA5]).unwrap().collect();
        let data_bits = (2 + 2 + 4) * 8;
        assert_eq!(bits.len(), 18 + data_bits + data_bits / 16);
        assert!(bits[..17].iter().all(|b| !b));
        assert!(bits[17]);
        // first word: length 0x0001 LE = bytes 0x01, 0x00, MSB first
        let word: Vec<u8> = bits[18..34].iter().map(|&b| b as u8).collect();
        assert_eq!(word, [0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0]);
        assert!(bits[34]); // stuffing
        let word: Vec<u8> = bits[35..43].iter().map(|&b| b as u8).collect();
        assert_eq!(word, [1, 0, 1, 0, 0, 1, 0, 1]);
        // every 17th bit after the preamble is a 1
        for i in (34..bits.len()).step_by(17) {
            assert!(bits[i], "stuffing bit {i}");
        }
        assert_eq!(OotxEncoder::new(&[0u8; 65]).err(), Some(Error::TooLong));
    }

    #[test]
    fn decode_info_frame_after_noise() {
        let info = sample_info();
        let mut d = OotxDecoder::new();
        // noise before the preamble
        for b in [true, false, true, true] {
            assert_eq!(d.push_bit(b), None);
        }
        let mut out = Vec::new();
        for bit in OotxEncoder::for_info(&info) {
            if let Some(r) = d.push_bit(bit) {
                out.push(r);
            }
        }
        assert_eq!(out.len(), 1);
        let frame = out[0].unwrap();
        assert_eq!(frame.payload().len(), 33);
        assert_eq!(frame.crc32(), crc32(frame.payload()));
        let back = frame.info().unwrap();
        assert_eq!(back.id, info.id);
        assert_eq!(back.fcal[0].gibphase, 1.25);
    }

    #[test]
    fn decoder_errors() {
        let bits: Vec<bool> = OotxEncoder::new(&[1, 2, 3, 4]).unwrap().collect();
        // flip a stuffing bit -> Malformed (0xFF payload so no 17-zero run, i.e. no new preamble)
        let mut b: Vec<bool> = OotxEncoder::new(&[0xFF; 4]).unwrap().collect();
        b[34] = false;
        let r: Vec<_> = {
            let mut d = OotxDecoder::new();
            b.iter().filter_map(|&x| d.push_bit(x)).collect()
        };
        assert_eq!(r, [Err(Error::Malformed)]);
        // flip a payload bit -> BadChecksum
        let mut b = bits.clone();
        b[40] = !b[40];
        let r: Vec<_> = {
            let mut d = OotxDecoder::new();
            b.iter().filter_map(|&x| d.push_bit(x)).collect()
        };
        assert_eq!(r, [Err(Error::BadChecksum)]);
        // a length over the bound -> TooLong: bytes [0x00, 0x01] = 256 LE, MSB first
        let mut d = OotxDecoder::new();
        let mut long = std::vec![false; 17];
        long.push(true);
        long.extend((0..16).map(|i| i == 15));
        let r: Vec<_> = long.iter().filter_map(|&x| d.push_bit(x)).collect();
        assert_eq!(r, [Err(Error::TooLong)]);
        // back-to-back frames both decode
        let mut d = OotxDecoder::new();
        let two: Vec<bool> = bits.iter().chain(bits.iter()).copied().collect();
        let r: Vec<_> = two.iter().filter_map(|&x| d.push_bit(x)).collect();
        assert_eq!(r.len(), 2);
        assert!(r.iter().all(|f| {
            f.as_ref()
                .map(|f| f.payload() == [1, 2, 3, 4])
                .unwrap_or(false)
        }));
    }

    proptest! {
        #[test]
        fn round_trip(payload in proptest::collection::vec(any::<u8>(), 0..=MAX_OOTX_PAYLOAD), noise in proptest::collection::vec(any::<bool>(), 0..40)) {
            // Noise holding a preamble of its own (17 zeros, then a one) starts a frame there,
            // as it should; the property is about noise that does not.
            let preamble = noise.windows(18).any(|w| w[..17].iter().all(|b| !b) && w[17]);
            prop_assume!(!preamble);
            let mut d = OotxDecoder::new();
            for &b in &noise { let _ = d.push_bit(b); }
            let r: Vec<_> = OotxEncoder::new(&payload).unwrap().filter_map(|b| d.push_bit(b)).collect();
            prop_assert_eq!(r.len(), 1);
            let frame = r[0].unwrap();
            prop_assert_eq!(frame.payload(), &payload[..]);
        }

        #[test]
        fn info_round_trip(v in proptest::collection::vec(-1000.0f32..1000.0, 10), id: u32, acc: [i8; 3]) {
            let mut info = sample_info();
            info.id = id;
            info.accel_dir = acc;
            for r in 0..2 {
                info.fcal[r] = RotorCalibration { phase: v[5*r], tilt: v[5*r+1], curve: v[5*r+2], gibphase: v[5*r+3], gibmag: v[5*r+4] };
            }
            let mut b = [0u8; INFO_V6_LEN];
            info.emit(&mut b);
            let back = BaseStationInfo::parse(&b).unwrap();
            for r in 0..2 {
                // float16 keeps 11 significant bits: relative error <= 2^-11
                prop_assert!((back.fcal[r].phase - info.fcal[r].phase).abs() <= info.fcal[r].phase.abs() / 2048.0 + 1e-7);
            }
            let mut b2 = [0u8; INFO_V6_LEN];
            back.emit(&mut b2);
            prop_assert_eq!(b, b2);
        }

        #[test]
        fn random_bits_never_panic(bits in proptest::collection::vec(any::<bool>(), 0..3000)) {
            let mut d = OotxDecoder::new();
            for b in bits { let _ = d.push_bit(b); }
        }

        #[test]
        fn random_info_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..40)) {
            let _ = BaseStationInfo::parse(&bytes);
        }
    }
}
