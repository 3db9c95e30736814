//! Mote identity: the 802.15.4 source address of a mote, written as the `<mote-id>` of the
//! Zenoh keys and the `mote` field of every sample (lower-case hex, 16 digits for an EUI-64, 4
//! for a short address: the one formatting is `lighthouse_proto::mac::Address`'s `Display`).
use std::fmt;
use std::str::FromStr;

use lighthouse_proto::mac::Address;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A mote's 802.15.4 address (the `<mote-id>` of `lighthouse/mote/<mote-id>/pose`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MoteId {
    /// A 16-bit short address (4 hex digits).
    Short(u16),
    /// An EUI-64 extended address as a number (16 hex digits).
    Extended(u64),
}

/// Text that is not a mote id (not 16 or 4 hex digits).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseMoteIdError(String);

impl fmt::Display for ParseMoteIdError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?} is not 16 or 4 hex digits", self.0)
    }
}

impl std::error::Error for ParseMoteIdError {}

/// A frame without a source address has no mote id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AbsentAddress;

impl fmt::Display for AbsentAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("the frame has no source address")
    }
}

impl std::error::Error for AbsentAddress {}

impl FromStr for MoteId {
    type Err = ParseMoteIdError;

    /// Parses 16 (extended) or 4 (short) hex digits (either case).
    fn from_str(text: &str) -> Result<MoteId, ParseMoteIdError> {
        let bad = || ParseMoteIdError(text.to_string());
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

impl TryFrom<Address> for MoteId {
    type Error = AbsentAddress;

    fn try_from(address: Address) -> Result<MoteId, AbsentAddress> {
        match address {
            Address::Extended(a) => Ok(MoteId::Extended(a)),
            Address::Short(a) => Ok(MoteId::Short(a)),
            Address::Absent => Err(AbsentAddress),
        }
    }
}

impl From<MoteId> for Address {
    fn from(id: MoteId) -> Address {
        match id {
            MoteId::Extended(a) => Address::Extended(a),
            MoteId::Short(a) => Address::Short(a),
        }
    }
}

impl fmt::Display for MoteId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        Address::from(*self).fmt(f)
    }
}

impl Serialize for MoteId {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for MoteId {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<MoteId, D::Error> {
        let text = <std::borrow::Cow<'de, str>>::deserialize(deserializer)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn round_trips_through_hex() {
        for id in [
            MoteId::Extended(0x0012_4b00_0a1b_2c3d),
            MoteId::Short(0xbeef),
            MoteId::Extended(1),
        ] {
            assert_eq!(id.to_string().parse::<MoteId>().unwrap(), id);
        }
        assert_eq!(MoteId::Extended(1).to_string(), "0000000000000001");
        assert_eq!(MoteId::Short(0xab).to_string(), "00ab");
        assert_eq!("00AB".parse::<MoteId>().unwrap(), MoteId::Short(0xab));
    }

    #[test]
    fn refuses_bad_text() {
        for text in ["", "123", "12345", "zzzz", "+123", "00000000000000001"] {
            let err = text.parse::<MoteId>().unwrap_err();
            assert!(err.to_string().contains("hex digits"), "{text}: {err}");
        }
    }

    #[test]
    fn serde_is_the_key_text() {
        let id = MoteId::Extended(0x0012_4b00_0000_0001);
        let json = serde_json::to_string(&id).unwrap();
        assert_eq!(json, "\"00124b0000000001\"");
        assert_eq!(serde_json::from_str::<MoteId>(&json).unwrap(), id);
        assert!(serde_json::from_str::<MoteId>("\"xyz\"").is_err());
        assert!(serde_json::from_str::<MoteId>("7").is_err());
    }

    #[test]
    fn converts_from_and_to_mac_addresses() {
        assert_eq!(
            MoteId::try_from(Address::Short(7)).unwrap(),
            MoteId::Short(7)
        );
        assert_eq!(MoteId::try_from(Address::Absent), Err(AbsentAddress));
        let id = MoteId::Extended(42);
        assert_eq!(MoteId::try_from(Address::from(id)).unwrap(), id);
    }

    proptest! {
        #[test]
        fn any_address_round_trips(a in any::<u64>(), s in any::<u16>()) {
            for id in [MoteId::Extended(a), MoteId::Short(s)] {
                prop_assert_eq!(id.to_string().parse::<MoteId>().unwrap(), id);
            }
        }
    }
}
