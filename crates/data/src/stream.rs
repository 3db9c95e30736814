//! Names of the angle streams (one per lighthouse and sweep axis): `azA`, `elA`, `azB`, `elB`, ...
use lighthouse_proto::Axis;

/// One angle stream: the sweeps of one axis of one lighthouse.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct AngleStream {
    /// Lighthouse index (0 = A, 1 = B, ...).
    pub lighthouse: usize,
    /// Sweep axis.
    pub axis: Axis,
}

impl AngleStream {
    /// The four streams of two lighthouses, in the column order of the angle logs
    /// (`azA, elA, azB, elB`).
    pub const TWO_LIGHTHOUSES: [AngleStream; 4] = [
        AngleStream::new(0, Axis::Azimuth),
        AngleStream::new(0, Axis::Elevation),
        AngleStream::new(1, Axis::Azimuth),
        AngleStream::new(1, Axis::Elevation),
    ];

    /// A stream.
    pub const fn new(lighthouse: usize, axis: Axis) -> Self {
        AngleStream { lighthouse, axis }
    }

    /// Index in `lighthouse * 2 + axis` order (the column of the angle logs).
    pub const fn index(self) -> usize {
        self.lighthouse * 2 + self.axis.index()
    }

    /// The stream of index `lighthouse * 2 + axis`.
    pub const fn from_index(index: usize) -> Self {
        AngleStream {
            lighthouse: index / 2,
            axis: Axis::from_bit(index % 2 == 1),
        }
    }

    /// The short name used in files: `az` or `el` then the lighthouse letter (`azA`, `elB`).
    pub fn name(self) -> String {
        let prefix = match self.axis {
            Axis::Azimuth => "az",
            Axis::Elevation => "el",
        };
        let letter = char::from(b'A' + (self.lighthouse.min(25) as u8));
        format!("{prefix}{letter}")
    }

    /// Parses a short name (`azA`, `elB`, ..., lighthouses A to Z).
    pub fn parse(name: &str) -> Option<Self> {
        let (axis, rest) = if let Some(rest) = name.strip_prefix("az") {
            (Axis::Azimuth, rest)
        } else if let Some(rest) = name.strip_prefix("el") {
            (Axis::Elevation, rest)
        } else {
            return None;
        };
        let mut letters = rest.chars();
        let letter = letters.next()?;
        if letters.next().is_some() || !letter.is_ascii_uppercase() {
            return None;
        }
        Some(AngleStream::new((letter as u8 - b'A') as usize, axis))
    }
}

impl std::fmt::Display for AngleStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for (i, s) in AngleStream::TWO_LIGHTHOUSES.iter().enumerate() {
            assert_eq!(s.index(), i);
            assert_eq!(AngleStream::from_index(i), *s);
            assert_eq!(AngleStream::parse(&s.name()), Some(*s));
        }
        assert_eq!(AngleStream::TWO_LIGHTHOUSES[3].name(), "elB");
        assert_eq!(
            AngleStream::parse("azC"),
            Some(AngleStream::new(2, Axis::Azimuth))
        );
        assert_eq!(AngleStream::parse("az"), None);
        assert_eq!(AngleStream::parse("xyA"), None);
        assert_eq!(AngleStream::parse("elAB"), None);
    }
}
