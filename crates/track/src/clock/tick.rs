//! A mote's u32 tick counter unwrapped into a u64 ([`TickUnwrap`]) by the one signed-step rule
//! ([`signed_step`]).

/// The signed step from the raw tick value `from` to `to`, read as signed 32-bit: forward
/// steps of up to 2^31 - 1 ticks are positive, anything further (mod 2^32) negative. The one
/// rule every unwrap of the mote's counter builds on.
#[inline]
pub fn signed_step(from: u32, to: u32) -> i32 {
    to.wrapping_sub(from) as i32
}

/// What [`TickUnwrap::step`] made of a raw value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickStep {
    /// Time moved forward (or stayed): the unwrapped value.
    Forward(u64),
    /// Time moved backward by less than the restart threshold: an impossible value.
    Backward,
    /// Time moved backward by more than the threshold: the mote restarted (to be confirmed).
    Restart,
}

/// Unwraps a mote's u32 tick counter into a u64 (wraps every 2^32 ticks, ~397 s at 10.82 MHz).
/// `u64::MAX` = not started (8 bytes instead of 16 with a flag; the counter cannot get there:
/// 54,000 years at 10.82 MHz).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickUnwrap {
    last: u64,
}

impl Default for TickUnwrap {
    fn default() -> Self {
        TickUnwrap { last: u64::MAX }
    }
}

impl TickUnwrap {
    /// Takes the next raw value. A step is read as signed 32-bit ([`signed_step`]), so forward
    /// jumps of up to 2^31 ticks (~198 s at 10.82 MHz) are time moving on, and bigger ones a
    /// restart.
    pub fn step(&mut self, raw: u32, restart_backstep_ticks: u64) -> TickStep {
        if self.last == u64::MAX {
            self.last = u64::from(raw);
            return TickStep::Forward(self.last);
        }
        let delta = signed_step(self.last as u32, raw);
        if delta >= 0 {
            self.last += delta as u64;
            TickStep::Forward(self.last)
        } else if u64::from(delta.unsigned_abs()) > restart_backstep_ticks {
            TickStep::Restart
        } else {
            TickStep::Backward
        }
    }

    /// Takes the next raw value of a log read in file order, where rows may be a little out of
    /// time order: a drop of more than 2^31 ticks below the previous raw value is the counter
    /// wrapping (time moves on), a smaller drop is time going back that far, and any rise
    /// (however large) is time moving on. Returns the unwrapped value.
    pub fn follow(&mut self, raw: u32) -> u64 {
        match self.last() {
            Some(last) if raw < last as u32 && (last as u32) - raw <= 1 << 31 => {
                self.rewind_to(raw)
            }
            _ => self.jump_to(raw),
        }
        self.last
    }

    /// Moves to `raw` the short way round ([`signed_step`]: forward up to 2^31 - 1 ticks, else
    /// back, never below 0), whatever the direction (reports out of time order, unwrapped to
    /// be sorted). Returns the unwrapped value.
    pub fn move_to(&mut self, raw: u32) -> u64 {
        match self.last() {
            Some(last) if signed_step(last as u32, raw) < 0 => self.rewind_to(raw),
            _ => self.jump_to(raw),
        }
        self.last
    }

    /// Starts again at the next value.
    pub fn reset(&mut self) {
        *self = TickUnwrap::default();
    }

    /// Moves on to `raw`, read as a forward step of up to 2^32 - 1 ticks (a confirmed jump).
    pub fn jump_to(&mut self, raw: u32) {
        if self.last == u64::MAX {
            self.last = u64::from(raw);
        } else {
            self.last += u64::from(raw.wrapping_sub(self.last as u32));
        }
    }

    /// Goes back to `raw`, read as a backward step of up to 2^32 - 1 ticks (a confirmed rewind).
    pub fn rewind_to(&mut self, raw: u32) {
        if self.last == u64::MAX {
            self.last = u64::from(raw);
        } else {
            self.last = self
                .last
                .saturating_sub(u64::from((self.last as u32).wrapping_sub(raw)));
        }
    }

    /// The latest unwrapped value, if any.
    pub fn last(&self) -> Option<u64> {
        (self.last != u64::MAX).then_some(self.last)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwraps_the_u32_tick_counter() {
        let mut t = TickUnwrap::default();
        assert_eq!(t.last(), None);
        assert_eq!(
            t.step(u32::MAX - 10, 1000),
            TickStep::Forward(u64::from(u32::MAX - 10))
        );
        assert_eq!(t.step(5, 1000), TickStep::Forward(u64::from(u32::MAX) + 6));
        assert_eq!(
            t.step(100, 1000),
            TickStep::Forward(u64::from(u32::MAX) + 101)
        );
        // A small step back is impossible (dropped), the counter does not move.
        assert_eq!(t.step(50, 1000), TickStep::Backward);
        assert_eq!(
            t.step(101, 1000),
            TickStep::Forward(u64::from(u32::MAX) + 102)
        );
        // A big step back is a restart.
        assert_eq!(t.step(101u32.wrapping_sub(5000), 1000), TickStep::Restart);
        t.reset();
        assert_eq!(t.step(7, 1000), TickStep::Forward(7));
    }

    #[test]
    fn jumps_and_rewinds_are_read_the_long_way() {
        let mut t = TickUnwrap::default();
        t.jump_to(10);
        assert_eq!(t.last(), Some(10));
        // A jump of more than 2^31 (a step would call it a restart) moves forward.
        t.jump_to(5);
        assert_eq!(t.last(), Some(u64::from(u32::MAX) + 6));
        // A rewind of more than 2^31 (a step would call it forward) goes back.
        t.rewind_to(20);
        assert_eq!(t.last(), Some(20));
        // Never below zero.
        t.rewind_to(30);
        assert_eq!(t.last(), Some(0));
        let mut fresh = TickUnwrap::default();
        fresh.rewind_to(9);
        assert_eq!(fresh.last(), Some(9));
    }

    #[test]
    fn follows_a_log_in_file_order() {
        let mut t = TickUnwrap::default();
        assert_eq!(t.follow(4_294_967_000), 4_294_967_000);
        // A big drop is a wrap, a rise (even past 2^31) time moving on, a small drop a rewind.
        assert_eq!(t.follow(100), (1 << 32) + 100);
        assert_eq!(t.follow(50), (1 << 32) + 50);
        assert_eq!(t.follow(3_000_000_000), (1 << 32) + 3_000_000_000);
        assert_eq!(t.follow(3_000_000_000 - (1 << 31)), (1 << 32) + 852_516_352);
        assert_eq!(t.follow(0), 1 << 32);
        assert_eq!(t.follow(4_000_000_000), (1 << 32) + 4_000_000_000);
        assert_eq!(t.follow(5), (2 << 32) + 5);
    }

    #[test]
    fn moves_the_short_way_round_either_way() {
        let mut t = TickUnwrap::default();
        assert_eq!(t.move_to(u32::MAX - 1), u64::from(u32::MAX - 1));
        assert_eq!(t.move_to(3), u64::from(u32::MAX) + 4);
        assert_eq!(t.move_to(u32::MAX), u64::from(u32::MAX));
        assert_eq!(
            t.move_to(u32::MAX - (1 << 31)),
            u64::from(u32::MAX - (1 << 31))
        );
        // Exactly 2^31 ahead is read as 2^31 back, which would be below 0.
        assert_eq!(t.move_to(u32::MAX), 0);
    }

    #[test]
    fn the_signed_step_is_the_short_way_round() {
        assert_eq!(signed_step(u32::MAX, 4), 5);
        assert_eq!(signed_step(4, u32::MAX), -5);
        assert_eq!(signed_step(0, 1 << 31), i32::MIN);
        assert_eq!(signed_step(0, (1 << 31) - 1), i32::MAX);
    }
}
