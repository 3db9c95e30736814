//! Photodiode edges to pulses: pairs a rising edge with the next falling edge (active-high
//! receiver output, FACTS.md §3) and measures the width with wrapping `u32` arithmetic.

/// A light pulse: rising-edge tick and width in ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pulse {
    /// Tick of the rising edge.
    pub rise: u32,
    /// Falling edge minus rising edge, modulo 2^32.
    pub width: u32,
}

/// Pairs edges into pulses; counts edges that do not pair.
#[derive(Debug, Clone, Copy, Default)]
pub struct EdgeDecoder {
    rise: Option<u32>,
    unpaired: u32,
}

impl EdgeDecoder {
    /// A decoder waiting for a rising edge.
    pub const fn new() -> EdgeDecoder {
        EdgeDecoder {
            rise: None,
            unpaired: 0,
        }
    }

    /// One edge. Returns the pulse a falling edge completes. A second rising edge without a
    /// falling one in between (a lost interrupt) restarts the pulse; a falling edge without a
    /// rising one is dropped. Both are counted in [`Self::unpaired_edges`].
    pub fn on_edge(&mut self, tick: u32, rising: bool) -> Option<Pulse> {
        if rising {
            if self.rise.replace(tick).is_some() {
                self.unpaired += 1;
            }
            None
        } else if let Some(rise) = self.rise.take() {
            Some(Pulse {
                rise,
                width: tick.wrapping_sub(rise),
            })
        } else {
            self.unpaired += 1;
            None
        }
    }

    /// The rising edge of the pulse in progress (light is on now), if any.
    pub const fn open_rise(&self) -> Option<u32> {
        self.rise
    }

    /// Edges that did not form a pulse.
    pub const fn unpaired_edges(&self) -> u32 {
        self.unpaired
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_edges_and_handles_wrap() {
        let mut d = EdgeDecoder::new();
        assert_eq!(d.on_edge(100, true), None);
        assert_eq!(
            d.on_edge(725, false),
            Some(Pulse {
                rise: 100,
                width: 625
            })
        );
        // rising just before the counter wraps, falling after it
        assert_eq!(d.on_edge(u32::MAX - 99, true), None);
        assert_eq!(
            d.on_edge(525, false),
            Some(Pulse {
                rise: u32::MAX - 99,
                width: 625
            })
        );
        assert_eq!(d.unpaired_edges(), 0);
    }

    #[test]
    fn unpaired_edges_are_counted_not_paired() {
        let mut d = EdgeDecoder::new();
        assert_eq!(d.on_edge(10, false), None);
        assert_eq!(d.on_edge(20, true), None);
        assert_eq!(d.on_edge(30, true), None); // lost falling edge: restart at 30
        assert_eq!(
            d.on_edge(50, false),
            Some(Pulse {
                rise: 30,
                width: 20
            })
        );
        assert_eq!(d.unpaired_edges(), 2);
    }
}
