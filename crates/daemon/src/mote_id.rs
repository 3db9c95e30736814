//! Mote identity: the 802.15.4 source address of a mote, printed as the `<mote-id>` of the
//! Zenoh keys (lower-case hex, 16 digits for an EUI-64, 4 for a short address).
use std::fmt;

/// A mote's 802.15.4 address (the `<mote-id>` of `lighthouse/mote/<mote-id>/pose`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MoteId {
    /// A 16-bit short address (4 hex digits).
    Short(u16),
    /// An EUI-64 extended address as a number (16 hex digits).
    Extended(u64),
}

impl MoteId {
    /// Parses 16 (extended) or 4 (short) hex digits; the message names what is wrong.
    pub fn parse_hex(text: &str) -> Result<MoteId, String> {
        let bad = || format!("{text:?} is not 16 or 4 hex digits");
        if !text.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad());
        }
        match text.len() {
            16 => u64::from_str_radix(text, 16)
                .map(MoteId::Extended)
                .map_err(|_| bad()),
            4 => u16::from_str_radix(text, 16)
                .map(MoteId::Short)
                .map_err(|_| bad()),
            _ => Err(bad()),
        }
    }
}

impl fmt::Display for MoteId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MoteId::Short(a) => write!(f, "{a:04x}"),
            MoteId::Extended(a) => write!(f, "{a:016x}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_through_hex() {
        for id in [
            MoteId::Extended(0x0012_4b00_0a1b_2c3d),
            MoteId::Short(0xbeef),
            MoteId::Extended(1),
        ] {
            assert_eq!(MoteId::parse_hex(&id.to_string()).unwrap(), id);
        }
        assert_eq!(MoteId::Extended(1).to_string(), "0000000000000001");
        assert_eq!(MoteId::Short(0xab).to_string(), "00ab");
    }

    #[test]
    fn refuses_bad_text() {
        for text in ["", "123", "12345", "zzzz", "+123", "00000000000000001"] {
            assert!(MoteId::parse_hex(text).is_err(), "{text}");
        }
    }
}
