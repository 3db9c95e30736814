//! Replaying an angle log as the gateway would deliver it, shared by the daemon's replay source
//! and `lighthouse replay`: each row re-encoded as a legacy frame in gateway bytes
//! ([`encode_angle_log`]), and paced by the mote's u32 tick counter ([`TickPacer`]): corrupt
//! tick values (a step backwards, e.g. take 5's rows with ticks 0, or a jump of more than half
//! the 32-bit range ahead) do not move the replay clock, a 32-bit wrap does.
use lighthouse_proto::legacy::{LegacyRepr, PACKET_LEN};

use crate::{AngleRow, RowStatus};

/// One angle-log row re-encoded: its mote time and its gateway bytes.
#[derive(Debug, Clone)]
pub struct EncodedRow {
    /// The row's mote ticks.
    pub mote_ticks: u32,
    /// A whole escaped HDLC `'P'` frame carrying the row as a legacy 9-byte PSDU.
    pub bytes: Vec<u8>,
}

/// Re-encodes the rows of an angle log that carry an angle (valid or not: the daemon counts
/// the invalid ones) and a usable tick count, as the gateway would deliver them: a legacy
/// 9-byte PSDU (sync = the row's ticks, laser = sync + the angle's sweep ticks at `tick_hz`)
/// plus two FCS slots, in a `'P'` frame. Returns the rows and how many were skipped.
pub fn encode_angle_log(
    rows: &[AngleRow],
    tick_hz: f64,
) -> Result<(Vec<EncodedRow>, usize), lighthouse_proto::Error> {
    let mut out = Vec::with_capacity(rows.len());
    let mut skipped = 0;
    for row in rows {
        let usable = matches!(row.status, RowStatus::Valid | RowStatus::AngleOutOfRange);
        let Some(angle) = row
            .angle
            .filter(|a| usable && a.rad.is_finite() && a.rad >= 0.0)
        else {
            skipped += 1;
            continue;
        };
        if !(row.mote_ticks >= 0.0 && row.mote_ticks <= f64::from(u32::MAX)) {
            skipped += 1;
            continue;
        }
        let sync_ticks = row.mote_ticks as u32;
        let sweep = lighthouse_proto::pulse::angle_rad_to_sweep_ticks(angle.rad, tick_hz);
        let repr = LegacyRepr {
            lighthouse: angle.stream.lighthouse as u8,
            axis: angle.stream.axis,
            sync_ticks,
            laser_ticks: sync_ticks.wrapping_add(sweep),
        };
        let mut psdu = [0u8; PACKET_LEN + 2];
        let len = lighthouse_proto::radio::emit_legacy(&repr, &mut psdu)?;
        let mut frame = [0u8; 64];
        let n = lighthouse_proto::gateway::encode_sniffer(0x0001, &psdu[..len], 11, &mut frame)?;
        out.push(EncodedRow {
            mote_ticks: sync_ticks,
            bytes: frame[..n].to_vec(),
        });
    }
    Ok((out, skipped))
}

/// The replay clock of one tick stream: feed every row's ticks in order with
/// [`TickPacer::offset_s`].
#[derive(Debug, Clone, Copy, Default)]
pub struct TickPacer {
    clock: Option<u32>,
    offset_s: f64,
}

impl TickPacer {
    /// A pacer whose first row is at 0 s.
    pub fn new() -> TickPacer {
        TickPacer::default()
    }

    /// The replay time of the next row with `ticks`, seconds from the first row, at `tick_hz`:
    /// forward steps of less than 2^31 ticks advance it, anything else (a backward step or a
    /// garbage value far ahead) leaves it where it is.
    pub fn offset_s(&mut self, ticks: u32, tick_hz: f64) -> f64 {
        match self.clock {
            None => self.clock = Some(ticks),
            Some(c) => {
                let step = ticks.wrapping_sub(c);
                if step < 1 << 31 {
                    self.offset_s += f64::from(step) / tick_hz;
                    self.clock = Some(ticks);
                }
            }
        }
        self.offset_s
    }
}

/// The replay time of each row, seconds from the first (see [`TickPacer`]).
pub fn pace_by_ticks(ticks: impl IntoIterator<Item = u32>, tick_hz: f64) -> Vec<f64> {
    let mut pacer = TickPacer::new();
    ticks
        .into_iter()
        .map(|t| pacer.offset_s(t, tick_hz))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(got: &[f64], want: &[f64]) {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-9, "{got:?} != {want:?}");
        }
    }

    #[test]
    fn a_tick_value_of_0_does_not_stall_the_replay() {
        // As take 5 (rows 2133, 2176 have ticks 0), ~55 s into a 10.82 MHz recording: with
        // `ticks - first` the 0 row would be due ~(2^32 - first) / hz = ~377 s later.
        let hz = 10.82e6;
        let first = 400_000_000u32;
        let t = pace_by_ticks(
            [
                first,
                first + 595_100_000,
                0,
                first + 595_200_000,
                0,
                first + 595_300_000,
            ],
            hz,
        );
        let s = |ticks: u32| f64::from(ticks) / hz;
        close(
            &t,
            &[
                0.0,
                s(595_100_000),
                s(595_100_000),
                s(595_200_000),
                s(595_200_000),
                s(595_300_000),
            ],
        );
        assert!(t.iter().all(|&x| x < 56.0), "{t:?}");
    }

    #[test]
    fn pacing_follows_the_mote_clock_and_ignores_corrupt_ticks() {
        let t = pace_by_ticks(
            [1_000_000, 2_000_000, 0, 3_000_000, 2_500_000, 4_000_000],
            10.0e6,
        );
        close(&t, &[0.0, 0.1, 0.1, 0.2, 0.2, 0.3]);
    }

    #[test]
    fn pacing_crosses_a_32_bit_wrap() {
        let t = pace_by_ticks([u32::MAX - 499_999, 500_000], 10.0e6);
        close(&t, &[0.0, 0.1]);
    }
}
