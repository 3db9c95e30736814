//! The paper's bare SCuM radio payloads: the 9-byte lighthouse packet and the 17-byte IMU packet (type 105).
//!
//! Layout (FACTS.md §3, scum-test-code `lighthouse.c`): byte 0 = `(lighthouse << 1) | axis`,
//! bytes 1-4 sync time u32 LE, bytes 5-8 laser time u32 LE. The IMU packet: byte 0 = 105,
//! accel x/y/z and gyro x/y/z as i16 LE, then a u32 LE timestamp. No address, no counter.

use core::fmt;

use crate::pulse::sweep_ticks_to_angle_rad;
use crate::{Axis, Error, FmtFn, LighthouseName, Result};

/// Byte ranges of the legacy packets.
pub mod field {
    /// A byte range inside a packet.
    pub type Field = core::ops::Range<usize>;
    /// Type byte: `(lighthouse << 1) | axis`, or 105 for IMU.
    pub const KIND: usize = 0;
    /// Sync time, u32 LE.
    pub const SYNC: Field = 1..5;
    /// Laser time, u32 LE.
    pub const LASER: Field = 5..9;
    /// IMU accelerometer x, y, z (i16 LE each).
    pub const IMU_ACCEL: Field = 1..7;
    /// IMU gyroscope x, y, z (i16 LE each).
    pub const IMU_GYRO: Field = 7..13;
    /// IMU timestamp, u32 LE.
    pub const IMU_TICKS: Field = 13..17;
}

/// Length of the lighthouse packet (without the radio's 2 CRC bytes).
pub const PACKET_LEN: usize = 9;
/// Length of the IMU packet (without the radio's 2 CRC bytes).
pub const IMU_PACKET_LEN: usize = 17;
/// Type byte of the IMU packet.
pub const IMU_KIND: u8 = 105;

fn u32_at(b: &[u8], f: field::Field) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[f]);
    u32::from_le_bytes(a)
}

fn i16_at(b: &[u8], at: usize) -> i16 {
    i16::from_le_bytes([b[at], b[at + 1]])
}

/// A read/write view of a legacy 9-byte lighthouse packet (or a 17-byte IMU packet).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LegacyPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> LegacyPacket<T> {
    /// Wrap a buffer without checking its length.
    pub const fn new_unchecked(buffer: T) -> Self {
        LegacyPacket { buffer }
    }

    /// Wrap a buffer and check it is long enough for the packet its type byte announces.
    pub fn new_checked(buffer: T) -> Result<Self> {
        let p = Self::new_unchecked(buffer);
        p.check_len()?;
        Ok(p)
    }

    /// Check the buffer holds the whole packet (9 bytes, or 17 for the IMU type).
    pub fn check_len(&self) -> Result<()> {
        let b = self.buffer.as_ref();
        let need = match b.first() {
            None => return Err(Error::Truncated),
            Some(&IMU_KIND) => IMU_PACKET_LEN,
            Some(_) => PACKET_LEN,
        };
        if b.len() < need {
            Err(Error::Truncated)
        } else {
            Ok(())
        }
    }

    /// Give the buffer back.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The type byte.
    pub fn kind(&self) -> u8 {
        self.buffer.as_ref()[field::KIND]
    }

    /// The sync time (ticks of the mote clock).
    pub fn sync_ticks(&self) -> u32 {
        u32_at(self.buffer.as_ref(), field::SYNC)
    }

    /// The laser time (ticks of the mote clock).
    pub fn laser_ticks(&self) -> u32 {
        u32_at(self.buffer.as_ref(), field::LASER)
    }

    /// IMU accelerometer (x, y, z).
    pub fn imu_accel(&self) -> [i16; 3] {
        let b = self.buffer.as_ref();
        let s = field::IMU_ACCEL.start;
        [i16_at(b, s), i16_at(b, s + 2), i16_at(b, s + 4)]
    }

    /// IMU gyroscope (x, y, z).
    pub fn imu_gyro(&self) -> [i16; 3] {
        let b = self.buffer.as_ref();
        let s = field::IMU_GYRO.start;
        [i16_at(b, s), i16_at(b, s + 2), i16_at(b, s + 4)]
    }

    /// IMU timestamp.
    pub fn imu_ticks(&self) -> u32 {
        u32_at(self.buffer.as_ref(), field::IMU_TICKS)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> LegacyPacket<T> {
    /// Set the type byte.
    pub fn set_kind(&mut self, kind: u8) {
        self.buffer.as_mut()[field::KIND] = kind;
    }
    /// Set the sync time.
    pub fn set_sync_ticks(&mut self, v: u32) {
        self.buffer.as_mut()[field::SYNC].copy_from_slice(&v.to_le_bytes());
    }
    /// Set the laser time.
    pub fn set_laser_ticks(&mut self, v: u32) {
        self.buffer.as_mut()[field::LASER].copy_from_slice(&v.to_le_bytes());
    }
    /// Set the IMU accelerometer and gyroscope values.
    pub fn set_imu(&mut self, accel: [i16; 3], gyro: [i16; 3]) {
        let b = self.buffer.as_mut();
        for (i, v) in accel.iter().chain(gyro.iter()).enumerate() {
            let at = field::IMU_ACCEL.start + 2 * i;
            b[at..at + 2].copy_from_slice(&v.to_le_bytes());
        }
    }
    /// Set the IMU timestamp.
    pub fn set_imu_ticks(&mut self, v: u32) {
        self.buffer.as_mut()[field::IMU_TICKS].copy_from_slice(&v.to_le_bytes());
    }
}

/// One lighthouse measurement in the paper's packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LegacyRepr {
    /// 0 = A, 1 = B (the paper's firmware knows only two).
    pub lighthouse: u8,
    /// Which sweep.
    pub axis: Axis,
    /// Mote time of the sync pulse's rising edge.
    pub sync_ticks: u32,
    /// Mote time of the laser pulse's rising edge.
    pub laser_ticks: u32,
}

impl LegacyRepr {
    /// Parse a checked packet. Type bytes other than 0..=3 are rejected (`UnknownType`).
    pub fn parse<T: AsRef<[u8]> + ?Sized>(packet: &LegacyPacket<&T>) -> Result<LegacyRepr> {
        packet.check_len()?;
        let kind = packet.kind();
        if kind > 3 {
            return Err(Error::UnknownType(kind));
        }
        Ok(LegacyRepr {
            lighthouse: kind >> 1,
            axis: Axis::from_bit(kind & 1 != 0),
            sync_ticks: packet.sync_ticks(),
            laser_ticks: packet.laser_ticks(),
        })
    }

    /// Bytes needed to emit.
    pub const fn buffer_len(&self) -> usize {
        PACKET_LEN
    }

    /// The type byte this repr emits (`lighthouse` is truncated to 7 bits).
    pub const fn kind(&self) -> u8 {
        ((self.lighthouse & 0x7f) << 1) | self.axis as u8
    }

    /// Write into a packet of at least [`Self::buffer_len`] bytes.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut LegacyPacket<T>) {
        packet.set_kind(self.kind());
        packet.set_sync_ticks(self.sync_ticks);
        packet.set_laser_ticks(self.laser_ticks);
    }
}

impl LegacyRepr {
    /// Ticks from sync to laser (wrapping).
    pub const fn sweep_ticks(&self) -> u32 {
        self.laser_ticks.wrapping_sub(self.sync_ticks)
    }

    /// The packet as `lighthouse decode` prints it, with the sweep also as an angle (degrees) at
    /// the mote's tick rate: `lh=B az sync=S laser=L sweep=W angle_deg=A.AAAA`.
    pub fn display_with_angle(&self, tick_hz: f64) -> impl fmt::Display + '_ {
        FmtFn(move |f: &mut fmt::Formatter<'_>| self.write(f, Some(tick_hz)))
    }

    fn write(&self, f: &mut fmt::Formatter<'_>, tick_hz: Option<f64>) -> fmt::Result {
        let sweep = self.sweep_ticks();
        write!(
            f,
            "lh={} {} sync={} laser={} sweep={sweep}",
            LighthouseName(self.lighthouse),
            self.axis,
            self.sync_ticks,
            self.laser_ticks,
        )?;
        match tick_hz {
            Some(hz) => write!(
                f,
                " angle_deg={:.4}",
                sweep_ticks_to_angle_rad(sweep, hz).to_degrees()
            ),
            None => Ok(()),
        }
    }
}

/// `lh=B az sync=S laser=L sweep=W` (sweep = laser - sync, wrapping).
impl fmt::Display for LegacyRepr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.write(f, None)
    }
}

/// One IMU sample in the later SCuM branch's packet (type 105).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LegacyImuRepr {
    /// Accelerometer x, y, z (raw sensor units).
    pub accel: [i16; 3],
    /// Gyroscope x, y, z (raw sensor units).
    pub gyro: [i16; 3],
    /// Mote time of the sample.
    pub ticks: u32,
}

impl LegacyImuRepr {
    /// Parse a checked packet whose type byte is 105.
    pub fn parse<T: AsRef<[u8]> + ?Sized>(packet: &LegacyPacket<&T>) -> Result<LegacyImuRepr> {
        packet.check_len()?;
        if packet.kind() != IMU_KIND {
            return Err(Error::UnknownType(packet.kind()));
        }
        Ok(LegacyImuRepr {
            accel: packet.imu_accel(),
            gyro: packet.imu_gyro(),
            ticks: packet.imu_ticks(),
        })
    }

    /// Bytes needed to emit.
    pub const fn buffer_len(&self) -> usize {
        IMU_PACKET_LEN
    }

    /// Write into a packet of at least [`Self::buffer_len`] bytes.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut LegacyPacket<T>) {
        packet.set_kind(IMU_KIND);
        packet.set_imu(self.accel, self.gyro);
        packet.set_imu_ticks(self.ticks);
    }
}

/// `accel=[x, y, z] gyro=[x, y, z] ticks=T`.
impl fmt::Display for LegacyImuRepr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let LegacyImuRepr { accel, gyro, ticks } = *self;
        fmt::Display::fmt(&crate::report::ImuRepr { accel, gyro, ticks }, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // lighthouse B (1), elevation: type 3; sync 0x00A1B2C3, laser 0x00A1F00D
    static PACKET: [u8; 9] = [0x03, 0xC3, 0xB2, 0xA1, 0x00, 0x0D, 0xF0, 0xA1, 0x00];

    #[test]
    fn deconstruct_and_parse() {
        let p = LegacyPacket::new_checked(&PACKET[..]).unwrap();
        assert_eq!(p.kind(), 3);
        assert_eq!(p.sync_ticks(), 0x00A1_B2C3);
        assert_eq!(p.laser_ticks(), 0x00A1_F00D);
        let r = LegacyRepr::parse(&p).unwrap();
        assert_eq!(
            r,
            LegacyRepr {
                lighthouse: 1,
                axis: Axis::Elevation,
                sync_ticks: 0x00A1_B2C3,
                laser_ticks: 0x00A1_F00D
            }
        );
    }

    #[test]
    fn construct() {
        let r = LegacyRepr {
            lighthouse: 1,
            axis: Axis::Elevation,
            sync_ticks: 0x00A1_B2C3,
            laser_ticks: 0x00A1_F00D,
        };
        let mut buf = [0u8; 9];
        r.emit(&mut LegacyPacket::new_unchecked(&mut buf[..]));
        assert_eq!(buf, PACKET);
    }

    #[test]
    fn imu_round_trip_and_bytes() {
        let r = LegacyImuRepr {
            accel: [1, -2, 300],
            gyro: [-32768, 32767, 0],
            ticks: 0x0102_0304,
        };
        let mut buf = [0u8; 17];
        r.emit(&mut LegacyPacket::new_unchecked(&mut buf[..]));
        assert_eq!(
            buf,
            [
                105, 1, 0, 0xFE, 0xFF, 0x2C, 0x01, 0x00, 0x80, 0xFF, 0x7F, 0, 0, 4, 3, 2, 1
            ]
        );
        let p = LegacyPacket::new_checked(&buf[..]).unwrap();
        assert_eq!(LegacyImuRepr::parse(&p).unwrap(), r);
        assert_eq!(LegacyRepr::parse(&p), Err(Error::UnknownType(105)));
    }

    #[test]
    fn bad_input() {
        assert_eq!(
            LegacyPacket::new_checked(&[][..]).err(),
            Some(Error::Truncated)
        );
        assert_eq!(
            LegacyPacket::new_checked(&PACKET[..8]).err(),
            Some(Error::Truncated)
        );
        assert_eq!(
            LegacyPacket::new_checked(&[105u8; 16][..]).err(),
            Some(Error::Truncated)
        );
        let mut bad = PACKET;
        bad[0] = 4;
        let p = LegacyPacket::new_checked(&bad[..]).unwrap();
        assert_eq!(LegacyRepr::parse(&p), Err(Error::UnknownType(4)));
        // an unchecked view of a short buffer is rejected by parse, not a panic
        assert_eq!(
            LegacyRepr::parse(&LegacyPacket::new_unchecked(&PACKET[..3])),
            Err(Error::Truncated)
        );
    }

    proptest::proptest! {
        #[test]
        fn round_trip(lh in 0u8..128, el: bool, s: u32, l: u32) {
            let r = LegacyRepr { lighthouse: lh, axis: Axis::from_bit(el), sync_ticks: s, laser_ticks: l };
            let mut buf = [0u8; 9];
            r.emit(&mut LegacyPacket::new_unchecked(&mut buf[..]));
            let p = LegacyPacket::new_unchecked(&buf[..]);
            if lh <= 1 {
                proptest::prop_assert_eq!(LegacyRepr::parse(&p), Ok(r));
            } else {
                proptest::prop_assert!(LegacyRepr::parse(&p).is_err());
            }
        }

        #[test]
        fn imu_round_trip(a: [i16; 3], g: [i16; 3], t: u32) {
            let r = LegacyImuRepr { accel: a, gyro: g, ticks: t };
            let mut buf = [0u8; 17];
            r.emit(&mut LegacyPacket::new_unchecked(&mut buf[..]));
            proptest::prop_assert_eq!(LegacyImuRepr::parse(&LegacyPacket::new_unchecked(&buf[..])), Ok(r));
        }

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..40)) {
            let p = LegacyPacket::new_unchecked(&bytes[..]);
            let _ = LegacyRepr::parse(&p);
            let _ = LegacyImuRepr::parse(&p);
        }
    }
}
