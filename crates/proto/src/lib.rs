//! Every byte format and timing rule shared by the SCuM mote and the host (no_std, no alloc).
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![deny(missing_docs)]

pub mod forward;
pub mod gateway;
pub mod host;
pub mod legacy;
pub mod mac;
pub mod ootx;
pub mod pulse;
pub mod radio;
pub mod report;
pub mod security;

#[cfg(test)]
mod fixtures;

/// Which of a lighthouse's two rotors swept: the horizontal (azimuth) or vertical (elevation) one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Axis {
    /// The azimuth sweep (sync axis bit 0).
    Azimuth = 0,
    /// The elevation sweep (sync axis bit 1).
    Elevation = 1,
}

impl Axis {
    /// The axis for a sync pulse's axis bit.
    pub const fn from_bit(bit: bool) -> Axis {
        if bit { Axis::Elevation } else { Axis::Azimuth }
    }
    /// The axis bit as a number (0 azimuth, 1 elevation).
    pub const fn index(self) -> usize {
        self as usize
    }
}

/// `az` or `el`, as `lighthouse decode` prints an axis.
impl core::fmt::Display for Axis {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Axis::Azimuth => "az",
            Axis::Elevation => "el",
        })
    }
}

/// A lighthouse index shown as its letter (0 = `A` .. 25 = `Z`), or as the number past `Z`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LighthouseName(pub u8);

impl core::fmt::Display for LighthouseName {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.0 {
            i @ 0..26 => write!(f, "{}", char::from(b'A' + i)),
            i => write!(f, "{i}"),
        }
    }
}

/// Bytes shown as lowercase hex, two digits each, no separator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Hex<'a>(pub &'a [u8]);

impl core::fmt::Display for Hex<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        self.0.iter().try_for_each(|b| write!(f, "{b:02x}"))
    }
}

/// A closure as a `Display` (`core::fmt::from_fn` is newer than the crate's minimum Rust).
pub(crate) struct FmtFn<F>(pub(crate) F);

impl<F: Fn(&mut core::fmt::Formatter<'_>) -> core::fmt::Result> core::fmt::Display for FmtFn<F> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        (self.0)(f)
    }
}

/// What went wrong while parsing or emitting a wire format. Small and `Copy` (no_std).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Error {
    /// The input is shorter than the format needs.
    Truncated,
    /// A length or field value is impossible for this format (e.g. trailing bytes, bad length byte).
    Malformed,
    /// A CRC / FCS did not match.
    BadChecksum,
    /// The payload's version byte is not one we know.
    UnknownVersion(u8),
    /// A frame type / code this parser cannot interpret.
    UnknownType(u8),
    /// The output buffer is too small for what must be written.
    BufferTooSmall,
    /// A frame is longer than the decoder's bounded buffer (or the format's maximum).
    TooLong,
    /// A valid but unsupported feature (e.g. 802.15.4 security headers).
    Unsupported,
}

impl core::fmt::Display for Error {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Error::Truncated => f.write_str("input truncated"),
            Error::Malformed => f.write_str("malformed field or length"),
            Error::BadChecksum => f.write_str("checksum mismatch"),
            Error::UnknownVersion(v) => write!(f, "unknown version {v}"),
            Error::UnknownType(t) => write!(f, "unknown frame type 0x{t:02x}"),
            Error::BufferTooSmall => f.write_str("output buffer too small"),
            Error::TooLong => f.write_str("frame too long"),
            Error::Unsupported => f.write_str("unsupported feature"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for Error {}

/// The crate's result type.
pub type Result<T> = core::result::Result<T, Error>;
