//! Our framed radio payload (inside an 802.15.4-2015 data frame): a version byte, then TLV records
//! (lighthouse reports, IMU samples); several records batch into one frame to save radio time.
//!
//! Layout: byte 0 = [`PAYLOAD_VERSION`]; then records `type u8, len u8, value[len]`. A reader skips
//! record types it does not know (forward compatible) and reads only the prefix of a known record's
//! value it understands (a longer value from a newer writer is accepted).
//! - Report (type 0x01, 10 bytes): `lighthouse u8`, `flags u8` (bit 0 axis, bit 1 OOTX bit
//!   present, bit 2 OOTX bit value), `sync_ticks u32 LE`, `sweep_ticks u32 LE`.
//! - IMU (type 0x02, 16 bytes): accel x/y/z i16 LE, gyro x/y/z i16 LE, `ticks u32 LE`.
//! - Station info (type 0x03, 34 bytes for v6): `lighthouse u8`, then the base station's OOTX
//!   payload exactly as it was received (the 33-byte v6 info block, [`BaseStationInfo`]). The
//!   mote assembles the OOTX frames and sends the decoded block now and then.

use crate::ootx::{BaseStationInfo, INFO_V6_LEN};
use crate::{Axis, Error, Result};

/// Version byte this crate writes and reads.
pub const PAYLOAD_VERSION: u8 = 1;
/// Largest 802.15.4 PSDU (incl. the 2-byte FCS).
pub const RADIO_MAX_PSDU: usize = 127;
/// Record type of a lighthouse report.
pub const KIND_REPORT: u8 = 0x01;
/// Record type of an IMU sample.
pub const KIND_IMU: u8 = 0x02;
/// Record type of a base station's info block (OOTX payload) as a mote decoded it.
pub const KIND_STATION_INFO: u8 = 0x03;
/// Value length of a report record.
pub const REPORT_LEN: usize = 10;
/// Value length of an IMU record.
pub const IMU_LEN: usize = 16;
/// Value length of a station-info record this crate writes (lighthouse index + the v6 block).
pub const STATION_INFO_LEN: usize = 1 + INFO_V6_LEN;
/// Bytes of a record header (type, len).
pub const RECORD_HEADER_LEN: usize = 2;

/// Byte ranges of the payload and of record values.
pub mod field {
    /// A byte range.
    pub type Field = core::ops::Range<usize>;
    /// Payload version byte.
    pub const VERSION: usize = 0;
    /// Start of the first record.
    pub const RECORDS: usize = 1;
    /// Report value: lighthouse index.
    pub const REPORT_LIGHTHOUSE: usize = 0;
    /// Report value: flags.
    pub const REPORT_FLAGS: usize = 1;
    /// Report value: sync ticks.
    pub const REPORT_SYNC: Field = 2..6;
    /// Report value: sweep ticks (laser minus sync).
    pub const REPORT_SWEEP: Field = 6..10;
    /// IMU value: accelerometer.
    pub const IMU_ACCEL: Field = 0..6;
    /// IMU value: gyroscope.
    pub const IMU_GYRO: Field = 6..12;
    /// IMU value: ticks.
    pub const IMU_TICKS: Field = 12..16;
    /// Station-info value: lighthouse index.
    pub const STATION_INFO_LIGHTHOUSE: usize = 0;
    /// Station-info value: start of the OOTX payload (to the end of the value).
    pub const STATION_INFO_PAYLOAD: usize = 1;
}

const FLAG_AXIS: u8 = 1;
const FLAG_OOTX_PRESENT: u8 = 2;
const FLAG_OOTX_BIT: u8 = 4;

/// One lighthouse sweep measured by the mote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ReportRepr {
    /// Lighthouse index (0 = A, 1 = B, ...).
    pub lighthouse: u8,
    /// Which sweep.
    pub axis: Axis,
    /// Mote time of the sync pulse's rising edge.
    pub sync_ticks: u32,
    /// Ticks from the sync rising edge to the laser rising edge.
    pub sweep_ticks: u32,
    /// The OOTX data bit of this slot's sync pulse, if the mote decoded one.
    pub ootx_bit: Option<bool>,
}

impl ReportRepr {
    /// The record value (without the type and length bytes).
    pub fn value(&self) -> [u8; REPORT_LEN] {
        let mut v = [0u8; REPORT_LEN];
        let mut flags = self.axis as u8;
        if let Some(bit) = self.ootx_bit {
            flags |= FLAG_OOTX_PRESENT | if bit { FLAG_OOTX_BIT } else { 0 };
        }
        v[field::REPORT_LIGHTHOUSE] = self.lighthouse;
        v[field::REPORT_FLAGS] = flags;
        v[field::REPORT_SYNC].copy_from_slice(&self.sync_ticks.to_le_bytes());
        v[field::REPORT_SWEEP].copy_from_slice(&self.sweep_ticks.to_le_bytes());
        v
    }
}

/// One IMU sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ImuRepr {
    /// Accelerometer x, y, z (raw units).
    pub accel: [i16; 3],
    /// Gyroscope x, y, z (raw units).
    pub gyro: [i16; 3],
    /// Mote time of the sample.
    pub ticks: u32,
}

/// A base station's info block (factory calibration, id, mode...) as the mote decoded it from
/// that station's OOTX frames.
///
/// Equality and hashing go by the bytes the record puts on the wire (the info's float16 fields,
/// so a NaN equals itself and `0.0` differs from `-0.0`), which makes it `Eq` although the info
/// holds floats.
#[derive(Debug, Clone, Copy)]
pub struct StationInfoRepr {
    /// Lighthouse index (0 = A, 1 = B, ...) of the station, as the mote attributes its syncs.
    pub lighthouse: u8,
    /// The station's info block.
    pub info: BaseStationInfo,
}

impl StationInfoRepr {
    /// The info block as it goes on the wire (33 bytes, v6).
    pub fn info_bytes(&self) -> [u8; INFO_V6_LEN] {
        let mut b = [0u8; INFO_V6_LEN];
        self.info.emit(&mut b);
        b
    }
}

impl PartialEq for StationInfoRepr {
    fn eq(&self, other: &Self) -> bool {
        self.lighthouse == other.lighthouse && self.info_bytes() == other.info_bytes()
    }
}

impl Eq for StationInfoRepr {}

impl core::hash::Hash for StationInfoRepr {
    fn hash<H: core::hash::Hasher>(&self, state: &mut H) {
        self.lighthouse.hash(state);
        self.info_bytes().hash(state);
    }
}

/// One record of a payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Record {
    /// A lighthouse report.
    Report(ReportRepr),
    /// An IMU sample.
    Imu(ImuRepr),
    /// A base station's info block.
    StationInfo(StationInfoRepr),
    /// A record type this reader does not know (skipped).
    Unknown {
        /// Its type byte.
        kind: u8,
    },
}

fn u32_at(b: &[u8], f: field::Field) -> u32 {
    u32::from_le_bytes([b[f.start], b[f.start + 1], b[f.start + 2], b[f.start + 3]])
}

fn i16x3(b: &[u8], start: usize) -> [i16; 3] {
    let at = |i: usize| i16::from_le_bytes([b[start + 2 * i], b[start + 2 * i + 1]]);
    [at(0), at(1), at(2)]
}

impl Record {
    /// Parse one record from its type and value. A known type with a value too short for it is
    /// `Malformed`; a station-info block of another protocol version is `UnknownVersion`.
    pub fn parse(kind: u8, value: &[u8]) -> Result<Record> {
        match kind {
            KIND_REPORT => {
                if value.len() < REPORT_LEN {
                    return Err(Error::Malformed);
                }
                let flags = value[field::REPORT_FLAGS];
                Ok(Record::Report(ReportRepr {
                    lighthouse: value[field::REPORT_LIGHTHOUSE],
                    axis: Axis::from_bit(flags & FLAG_AXIS != 0),
                    sync_ticks: u32_at(value, field::REPORT_SYNC),
                    sweep_ticks: u32_at(value, field::REPORT_SWEEP),
                    ootx_bit: (flags & FLAG_OOTX_PRESENT != 0)
                        .then_some(flags & FLAG_OOTX_BIT != 0),
                }))
            }
            KIND_IMU => {
                if value.len() < IMU_LEN {
                    return Err(Error::Malformed);
                }
                Ok(Record::Imu(ImuRepr {
                    accel: i16x3(value, field::IMU_ACCEL.start),
                    gyro: i16x3(value, field::IMU_GYRO.start),
                    ticks: u32_at(value, field::IMU_TICKS),
                }))
            }
            KIND_STATION_INFO => {
                let (&lighthouse, payload) = value.split_first().ok_or(Error::Malformed)?;
                let info = BaseStationInfo::parse(payload).map_err(|e| match e {
                    Error::Truncated => Error::Malformed,
                    e => e,
                })?;
                Ok(Record::StationInfo(StationInfoRepr { lighthouse, info }))
            }
            kind => Ok(Record::Unknown { kind }),
        }
    }

    /// The record's type byte.
    pub const fn kind(&self) -> u8 {
        match self {
            Record::Report(_) => KIND_REPORT,
            Record::Imu(_) => KIND_IMU,
            Record::StationInfo(_) => KIND_STATION_INFO,
            Record::Unknown { kind } => *kind,
        }
    }

    /// Bytes this record takes in a payload, header included.
    pub const fn buffer_len(&self) -> usize {
        RECORD_HEADER_LEN
            + match self {
                Record::Report(_) => REPORT_LEN,
                Record::Imu(_) => IMU_LEN,
                Record::StationInfo(_) => STATION_INFO_LEN,
                Record::Unknown { .. } => 0,
            }
    }

    /// Write the record (header + value) at the start of `out`; returns its length.
    /// `Unknown` records are written with an empty value; an `Unknown` carrying a known type is
    /// `Malformed` (it would not parse back).
    pub fn emit(&self, out: &mut [u8]) -> Result<usize> {
        let len = self.buffer_len();
        let out = out.get_mut(..len).ok_or(Error::BufferTooSmall)?;
        out[0] = self.kind();
        out[1] = (len - RECORD_HEADER_LEN) as u8;
        let v = &mut out[RECORD_HEADER_LEN..];
        match self {
            Record::Report(r) => {
                v.copy_from_slice(&r.value());
            }
            Record::Imu(imu) => {
                for (i, x) in imu.accel.iter().chain(imu.gyro.iter()).enumerate() {
                    v[2 * i..2 * i + 2].copy_from_slice(&x.to_le_bytes());
                }
                v[field::IMU_TICKS].copy_from_slice(&imu.ticks.to_le_bytes());
            }
            Record::StationInfo(s) => {
                v[field::STATION_INFO_LIGHTHOUSE] = s.lighthouse;
                v[field::STATION_INFO_PAYLOAD..].copy_from_slice(&s.info_bytes());
            }
            Record::Unknown { kind } => {
                if matches!(*kind, KIND_REPORT | KIND_IMU | KIND_STATION_INFO) {
                    return Err(Error::Malformed);
                }
            }
        }
        Ok(len)
    }
}

/// A view of a framed payload (the MAC payload, without FCS).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Payload<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Payload<T> {
    /// Wrap a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        Payload { buffer }
    }

    /// Wrap a buffer, checking it has a version byte equal to [`PAYLOAD_VERSION`].
    pub fn new_checked(buffer: T) -> Result<Self> {
        let p = Self::new_unchecked(buffer);
        p.check_len()?;
        match p.version() {
            PAYLOAD_VERSION => Ok(p),
            v => Err(Error::UnknownVersion(v)),
        }
    }

    /// Check the version byte is there.
    pub fn check_len(&self) -> Result<()> {
        if self.buffer.as_ref().is_empty() {
            Err(Error::Truncated)
        } else {
            Ok(())
        }
    }

    /// Give the buffer back.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The version byte (0 if the buffer is empty).
    pub fn version(&self) -> u8 {
        self.buffer.as_ref().first().copied().unwrap_or(0)
    }

    /// The raw record bytes.
    pub fn record_bytes(&self) -> &[u8] {
        self.buffer.as_ref().get(field::RECORDS..).unwrap_or(&[])
    }

    /// The records in order. A record too short for its type yields `Err(Malformed)` and iteration
    /// goes on; a record header running past the end yields `Err(Truncated)` and ends iteration.
    pub fn records(&self) -> Records<'_> {
        Records {
            rest: self.record_bytes(),
        }
    }
}

/// Iterator over a payload's records.
#[derive(Debug, Clone)]
pub struct Records<'a> {
    rest: &'a [u8],
}

impl Iterator for Records<'_> {
    type Item = Result<Record>;

    fn next(&mut self) -> Option<Result<Record>> {
        match *self.rest {
            [] => None,
            [kind, len, ref tail @ ..] if tail.len() >= len as usize => {
                let (value, rest) = tail.split_at(len as usize);
                self.rest = rest;
                Some(Record::parse(kind, value))
            }
            _ => {
                self.rest = &[];
                Some(Err(Error::Truncated))
            }
        }
    }
}

/// Writes a payload: the version byte, then as many records as fit.
#[derive(Debug)]
pub struct PayloadWriter<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl<'a> PayloadWriter<'a> {
    /// Start a payload in `buf` (writes the version byte).
    pub fn new(buf: &'a mut [u8]) -> Result<Self> {
        let first = buf.first_mut().ok_or(Error::BufferTooSmall)?;
        *first = PAYLOAD_VERSION;
        Ok(PayloadWriter { buf, len: 1 })
    }

    /// Append one record; `Err(BufferTooSmall)` (nothing written) if it does not fit.
    pub fn push(&mut self, record: &Record) -> Result<()> {
        let n = record.emit(&mut self.buf[self.len..])?;
        self.len += n;
        Ok(())
    }

    /// Append records in order until one does not fit; returns how many were written.
    pub fn extend(&mut self, records: &[Record]) -> usize {
        records.iter().take_while(|r| self.push(r).is_ok()).count()
    }

    /// Bytes left for records.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.len
    }

    /// Bytes written so far (version byte included).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no record has been written yet.
    pub fn is_empty(&self) -> bool {
        self.len == 1
    }

    /// Finish; returns the payload length.
    pub fn finish(self) -> usize {
        self.len
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    static PAYLOAD: [u8; 1 + 12 + 18 + 4] = [
        0x01, // version
        0x01, 0x0A, 0x01, 0x07, // report: lighthouse B, flags axis=el, ootx bit present = 1
        0x78, 0x56, 0x34, 0x12, // sync 0x12345678
        0x10, 0x27, 0x00, 0x00, // sweep 10000
        0x02, 0x10, // IMU
        0x01, 0x00, 0xFF, 0xFF, 0x00, 0x10, // accel 1, -1, 4096
        0x02, 0x00, 0xFE, 0xFF, 0x00, 0x00, // gyro 2, -2, 0
        0x44, 0x33, 0x22, 0x11, // ticks
        0x7F, 0x02, 0xAB, 0xCD, // unknown type 0x7f, 2 bytes
    ];

    #[test]
    fn parse_fixture() {
        let p = Payload::new_checked(&PAYLOAD[..]).unwrap();
        let mut it = p.records();
        assert_eq!(
            it.next(),
            Some(Ok(Record::Report(ReportRepr {
                lighthouse: 1,
                axis: Axis::Elevation,
                sync_ticks: 0x1234_5678,
                sweep_ticks: 10_000,
                ootx_bit: Some(true),
            })))
        );
        assert_eq!(
            it.next(),
            Some(Ok(Record::Imu(ImuRepr {
                accel: [1, -1, 4096],
                gyro: [2, -2, 0],
                ticks: 0x1122_3344
            })))
        );
        assert_eq!(it.next(), Some(Ok(Record::Unknown { kind: 0x7F })));
        assert_eq!(it.next(), None);
    }

    #[test]
    fn emit_fixture() {
        let mut buf = [0u8; 64];
        let mut w = PayloadWriter::new(&mut buf).unwrap();
        let records: std::vec::Vec<Record> = Payload::new_checked(&PAYLOAD[..])
            .unwrap()
            .records()
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(w.extend(&records[..2]), 2);
        let n = w.finish();
        assert_eq!(buf[..n], PAYLOAD[..31]);
    }

    #[test]
    fn bad_payloads() {
        assert_eq!(Payload::new_checked(&[][..]).err(), Some(Error::Truncated));
        assert_eq!(
            Payload::new_checked(&[2u8, 0x01][..]).err(),
            Some(Error::UnknownVersion(2))
        );
        // record header runs past the end: Truncated, then the iterator stops
        let p = Payload::new_checked(&[1u8, 0x01, 0x0A, 0x00][..]).unwrap();
        let v: std::vec::Vec<_> = p.records().collect();
        assert_eq!(v, [Err(Error::Truncated)]);
        // too-short report value: Malformed, next record still read
        let p = Payload::new_checked(&[1u8, 0x01, 0x01, 0x00, 0x55, 0x00][..]).unwrap();
        let v: std::vec::Vec<_> = p.records().collect();
        assert_eq!(
            v,
            [Err(Error::Malformed), Ok(Record::Unknown { kind: 0x55 })]
        );
        // a longer report (newer writer) is read by its known prefix
        let mut long = [0u8; 1 + 2 + 12];
        long[0] = 1;
        long[1] = KIND_REPORT;
        long[2] = 12;
        long[3] = 2;
        let p = Payload::new_checked(&long[..]).unwrap();
        let v: std::vec::Vec<_> = p.records().collect();
        assert!(matches!(
            v[..],
            [Ok(Record::Report(ReportRepr {
                lighthouse: 2,
                ootx_bit: None,
                ..
            }))]
        ));
    }

    #[test]
    fn writer_reports_how_many_fit() {
        let r = Record::Report(ReportRepr {
            lighthouse: 0,
            axis: Axis::Azimuth,
            sync_ticks: 1,
            sweep_ticks: 2,
            ootx_bit: None,
        });
        let mut buf = [0u8; 1 + 12 * 3 + 11];
        let mut w = PayloadWriter::new(&mut buf).unwrap();
        assert_eq!(w.extend(&[r; 5]), 3);
        assert_eq!(w.remaining(), 11);
        assert_eq!(w.push(&r), Err(Error::BufferTooSmall));
        assert_eq!(w.finish(), 37);
        assert_eq!(
            PayloadWriter::new(&mut []).err(),
            Some(Error::BufferTooSmall)
        );
        let mut buf = [0u8; 8];
        let mut w = PayloadWriter::new(&mut buf).unwrap();
        assert_eq!(
            w.push(&Record::Unknown { kind: KIND_IMU }),
            Err(Error::Malformed)
        );
    }

    /// A station-info record value (lighthouse B, the v6 block of `ootx::tests`-like values),
    /// every calibration value exact in float16.
    pub(crate) fn sample_station_info() -> StationInfoRepr {
        use crate::ootx::RotorCalibration;
        StationInfoRepr {
            lighthouse: 1,
            info: BaseStationInfo {
                fw_version: (436 << 6) | 6,
                id: 0x51B0_0001,
                fcal: [
                    RotorCalibration {
                        phase: 0.0625,
                        tilt: -0.007_812_5,
                        curve: 0.001_953_125,
                        gibphase: 1.25,
                        gibmag: -0.003_906_25,
                    },
                    RotorCalibration {
                        phase: -0.031_25,
                        tilt: 0.003_906_25,
                        curve: 0.0,
                        gibphase: 2.5,
                        gibmag: 0.015_625,
                    },
                ],
                sys_unlock_count: 3,
                hw_version: 9,
                accel_dir: [0, 127, -1],
                mode_current: 1,
                sys_faults: 0,
            },
        }
    }

    #[test]
    fn station_info_record_bytes() {
        let s = sample_station_info();
        let r = Record::StationInfo(s);
        assert_eq!(r.buffer_len(), 2 + 34);
        let mut buf = [0u8; 40];
        assert_eq!(r.emit(&mut buf), Ok(36));
        assert_eq!(&buf[..3], &[KIND_STATION_INFO, 34, 1]);
        // the info block as OOTX carries it: fw 0x6D06, id, phases 0x2C00 / 0xA800 ...
        assert_eq!(
            &buf[3..13],
            &[0x06, 0x6D, 0x01, 0x00, 0xB0, 0x51, 0x00, 0x2C, 0x00, 0xA8]
        );
        assert_eq!(&buf[3 + 31..36], &[1, 0]);
        assert_eq!(Record::parse(KIND_STATION_INFO, &buf[2..36]), Ok(r));
        let back = match Record::parse(KIND_STATION_INFO, &buf[2..36]) {
            Ok(Record::StationInfo(b)) => b,
            other => panic!("{other:?}"),
        };
        // the float fields come back exactly (all representable in float16)
        assert_eq!(back.info, s.info);
        assert_eq!(r.emit(&mut buf[..35]), Err(Error::BufferTooSmall));
        assert_eq!(
            Record::Unknown {
                kind: KIND_STATION_INFO
            }
            .emit(&mut buf),
            Err(Error::Malformed)
        );
    }

    #[test]
    fn bad_station_info_values() {
        let mut record = [0u8; 2 + STATION_INFO_LEN];
        Record::StationInfo(sample_station_info())
            .emit(&mut record)
            .unwrap();
        let mut value = [0u8; STATION_INFO_LEN + 3];
        value[..STATION_INFO_LEN].copy_from_slice(&record[2..]);
        // empty, or a block one byte short: Malformed
        assert_eq!(Record::parse(KIND_STATION_INFO, &[]), Err(Error::Malformed));
        assert_eq!(
            Record::parse(KIND_STATION_INFO, &value[..STATION_INFO_LEN - 1]),
            Err(Error::Malformed)
        );
        // a longer value (a newer block) is read by its v6 prefix
        assert_eq!(
            Record::parse(KIND_STATION_INFO, &value[..]),
            Ok(Record::StationInfo(sample_station_info()))
        );
        // another protocol version: UnknownVersion
        let mut v5 = value;
        v5[1] = (v5[1] & !0x3f) | 5;
        assert_eq!(
            Record::parse(KIND_STATION_INFO, &v5[..STATION_INFO_LEN]),
            Err(Error::UnknownVersion(5))
        );
        // in a payload: the bad record is an error and the next one is still read
        let mut payload = std::vec![PAYLOAD_VERSION, KIND_STATION_INFO, 10];
        payload.extend_from_slice(&value[..10]);
        payload.extend_from_slice(&[0x55, 0x00]);
        let p = Payload::new_checked(&payload[..]).unwrap();
        let v: std::vec::Vec<_> = p.records().collect();
        assert_eq!(
            v,
            [Err(Error::Malformed), Ok(Record::Unknown { kind: 0x55 })]
        );
    }

    #[test]
    fn station_info_equality_is_by_wire_bytes() {
        let a = sample_station_info();
        let mut b = a;
        b.info.fcal[1].curve = -0.0;
        assert_ne!(a, b);
        let mut n1 = a;
        n1.info.fcal[0].tilt = f32::NAN;
        let n2 = n1;
        assert_eq!(n1, n2);
        let mut c = a;
        c.lighthouse = 0;
        assert_ne!(a, c);
    }

    #[test]
    fn a_frame_has_room_for_station_info_and_six_reports() {
        let report = Record::Report(ReportRepr {
            lighthouse: 0,
            axis: Axis::Azimuth,
            sync_ticks: 1,
            sweep_ticks: 2,
            ootx_bit: Some(true),
        });
        // 127 - 15 (our MAC header) - 2 (FCS) = 110 bytes of payload
        let mut buf = [0u8; 110];
        let mut w = PayloadWriter::new(&mut buf).unwrap();
        w.push(&Record::StationInfo(sample_station_info())).unwrap();
        assert_eq!(w.extend(&[report; 8]), 6);
        assert_eq!(w.remaining(), 110 - 1 - 36 - 6 * 12);
    }

    pub(crate) fn record() -> impl Strategy<Value = Record> {
        prop_oneof![
            (
                any::<u8>(),
                any::<bool>(),
                any::<u32>(),
                any::<u32>(),
                proptest::option::of(any::<bool>())
            )
                .prop_map(|(lighthouse, el, sync_ticks, sweep_ticks, ootx_bit)| {
                    Record::Report(ReportRepr {
                        lighthouse,
                        axis: Axis::from_bit(el),
                        sync_ticks,
                        sweep_ticks,
                        ootx_bit,
                    })
                }),
            (any::<[i16; 3]>(), any::<[i16; 3]>(), any::<u32>())
                .prop_map(|(accel, gyro, ticks)| Record::Imu(ImuRepr { accel, gyro, ticks })),
            (any::<u8>(), any::<[u8; INFO_V6_LEN]>()).prop_map(|(lighthouse, mut block)| {
                // any bytes with protocol version 6 are a valid block
                block[0] = (block[0] & !0x3f) | 6;
                let info = BaseStationInfo::parse(&block).unwrap();
                Record::StationInfo(StationInfoRepr { lighthouse, info })
            }),
            (4u8..).prop_map(|kind| Record::Unknown { kind }),
        ]
    }

    proptest! {
        #[test]
        fn round_trip(records in proptest::collection::vec(record(), 0..12), cap in 1usize..130) {
            let mut buf = std::vec![0u8; cap];
            let mut w = PayloadWriter::new(&mut buf).unwrap();
            let n = w.extend(&records);
            let len = w.finish();
            let p = Payload::new_checked(&buf[..len]).unwrap();
            let back: std::vec::Vec<Record> = p.records().map(|r| r.unwrap()).collect();
            prop_assert_eq!(&back[..], &records[..n]);
            if n < records.len() {
                prop_assert!(records[n].buffer_len() > cap - len);
            }
        }

        #[test]
        fn random_station_info_values_never_panic(value in proptest::collection::vec(any::<u8>(), 0..48), v6: bool) {
            let mut value = value;
            if v6 && value.len() > 1 {
                value[1] = (value[1] & !0x3f) | 6;
            }
            match Record::parse(KIND_STATION_INFO, &value) {
                Ok(Record::StationInfo(s)) => {
                    prop_assert!(value.len() >= STATION_INFO_LEN);
                    prop_assert_eq!(value[1] & 0x3f, 6);
                    prop_assert_eq!(s.lighthouse, value[0]);
                    prop_assert_eq!(s.info.id, u32::from_le_bytes([value[3], value[4], value[5], value[6]]));
                    // emitting and parsing again gives the same record
                    let mut buf = [0u8; 2 + STATION_INFO_LEN];
                    Record::StationInfo(s).emit(&mut buf).unwrap();
                    prop_assert_eq!(Record::parse(KIND_STATION_INFO, &buf[2..]), Ok(Record::StationInfo(s)));
                }
                Ok(other) => prop_assert!(false, "parsed as {:?}", other),
                Err(e) if value.len() < STATION_INFO_LEN => prop_assert_eq!(e, Error::Malformed),
                Err(e) => prop_assert_eq!(e, Error::UnknownVersion(value[1] & 0x3f)),
            }
        }

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..130)) {
            if let Ok(p) = Payload::new_checked(&bytes[..]) {
                prop_assert!(p.records().count() <= bytes.len());
            }
        }
    }
}
