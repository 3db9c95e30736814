//! Every byte format and timing rule shared by the SCuM mote and the host (no_std, no alloc).
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![deny(missing_docs)]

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
