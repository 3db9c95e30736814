//! Sources of ground truth: take 5's truth angles (interpolated per stream, triangulated),
//! an OptiTrack Motive trajectory, or any closure (the simulator's truth).
//!
//! Every source answers in *truth time*: `truth_time_s = measurement time_s - truth offset`
//! (see [`crate::EvalConfig::truth_offset_s`]).
use std::collections::HashMap;

use lighthouse_data::{AngleStream, MotiveTake, TruthAngle};
use lighthouse_geometry::{AngleObservation, LighthousePose, triangulate, triangulate2};
use nalgebra::Point3;

use crate::error::{EvalError, Result};
use crate::input::EvalMeasurement;

/// Ground truth for an evaluation.
pub trait TruthSource {
    /// Short description for reports (`truth-angles`, `optitrack`, `sim`).
    fn name(&self) -> &str;

    /// The true position at `truth_time_s`, or `None` where the truth is unknown (outside the
    /// take, tracking lost).
    fn position_at(&self, truth_time_s: f64) -> Option<Point3<f64>>;

    /// The true angle (radians) of the measurement `m` made at `truth_time_s`, when the source
    /// knows it directly. The default is `None`: the engine then projects
    /// [`TruthSource::position_at`] through the poses.
    fn angle_of(&self, m: &EvalMeasurement, truth_time_s: f64) -> Option<f64> {
        let _ = (m, truth_time_s);
        None
    }

    /// The interval of truth time where this source is valid, when it knows one.
    fn valid_window(&self) -> Option<(f64, f64)> {
        None
    }

    /// How far apart (seconds) the samples are that the truth at `truth_time_s` is
    /// interpolated between, for sources that interpolate across gaps; `None` when unknown or
    /// not interpolated. Plots use it to leave out truth that is a straight line over a gap.
    fn interpolation_span_s(&self, truth_time_s: f64) -> Option<f64> {
        let _ = truth_time_s;
        None
    }
}

/// A closure `Fn(truth_time_s) -> Option<Point3>` as a truth source (for the simulator).
pub struct TruthFn<F> {
    name: String,
    position: F,
    window: Option<(f64, f64)>,
}

impl<F: Fn(f64) -> Option<Point3<f64>>> TruthFn<F> {
    /// A truth source called `name` that answers positions with `position`.
    pub fn new(name: impl Into<String>, position: F) -> Self {
        TruthFn {
            name: name.into(),
            position,
            window: None,
        }
    }

    /// The same, valid only for truth time in `[t0, t1]`.
    pub fn with_window(mut self, t0: f64, t1: f64) -> Self {
        self.window = Some((t0, t1));
        self
    }
}

impl<F: Fn(f64) -> Option<Point3<f64>>> TruthSource for TruthFn<F> {
    fn name(&self) -> &str {
        &self.name
    }
    fn position_at(&self, truth_time_s: f64) -> Option<Point3<f64>> {
        (self.position)(truth_time_s)
    }
    fn valid_window(&self) -> Option<(f64, f64)> {
        self.window
    }
}

/// Linear interpolation in a time-sorted series, clamped at both ends (numpy's `interp`).
fn interp(series: &[(f64, f64)], t: f64) -> Option<f64> {
    let first = series.first()?;
    let last = series.last()?;
    if t <= first.0 {
        return Some(first.1);
    }
    if t >= last.0 {
        return Some(last.1);
    }
    let i = series.partition_point(|(ts, _)| *ts <= t);
    let (t0, v0) = series[i - 1];
    let (t1, v1) = series[i];
    if t1 <= t0 {
        return Some(v1);
    }
    Some(v0 + (v1 - v0) * (t - t0) / (t1 - t0))
}

/// Truth from a truth-angles file (take 5): each angle stream's truth is interpolated at the
/// wanted time and the angles are triangulated through the poses (the method of
/// `shared/data/README.md`). A measurement's own truth angle is the file's value for its row
/// when it is asked at the row's own time (the file's time base), otherwise the stream
/// interpolated at the asked time (a re-timed truth, [`crate::EvalConfig::truth_time_scale`]).
pub struct TruthAngleSource {
    poses: Vec<LighthousePose>,
    /// Per stream index (`lighthouse * 2 + axis`), (time_s, truth angle rad) sorted by time.
    streams: Vec<Vec<(f64, f64)>>,
    /// Per row: (stream index, the file's time_s, truth angle rad).
    by_row: HashMap<usize, (usize, f64, f64)>,
    window: Option<(f64, f64)>,
}

impl TruthAngleSource {
    /// Builds the source. `window` is the interval of truth time where the file's truth is
    /// valid (take 5: [`lighthouse_data::truth::TAKE5_TRUTH_WINDOW_S`]), `None` to trust all of it.
    pub fn new(
        truth: &[TruthAngle],
        poses: &[LighthousePose],
        window: Option<(f64, f64)>,
    ) -> Result<Self> {
        let mut streams: Vec<Vec<(f64, f64)>> = vec![Vec::new(); 2 * poses.len()];
        let mut by_row = HashMap::with_capacity(truth.len());
        for t in truth {
            let series = streams.get_mut(t.stream.index()).ok_or_else(|| {
                EvalError::Inconsistent(format!(
                    "line {}: truth for {} but only {} poses",
                    t.line,
                    t.stream,
                    poses.len()
                ))
            })?;
            series.push((t.time_s, t.truth_deg.to_radians()));
            by_row.insert(
                t.row,
                (t.stream.index(), t.time_s, t.truth_deg.to_radians()),
            );
        }
        for (i, s) in streams.iter_mut().enumerate() {
            if s.is_empty() {
                return Err(EvalError::Inconsistent(format!(
                    "no truth angles for stream {}",
                    AngleStream::from_index(i)
                )));
            }
            s.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        Ok(TruthAngleSource {
            poses: poses.to_vec(),
            streams,
            by_row,
            window,
        })
    }

    /// The interpolated truth angle of `stream` at `truth_time_s`, radians.
    pub fn stream_angle_at(&self, stream: AngleStream, truth_time_s: f64) -> Option<f64> {
        interp(self.streams.get(stream.index())?, truth_time_s)
    }
}

/// The time between the two samples of `series` (sorted) that bracket `t`; `None` outside it.
fn bracket_span(series: &[(f64, f64)], t: f64) -> Option<f64> {
    let i = series.partition_point(|(ts, _)| *ts <= t);
    let (before, after) = (series.get(i.checked_sub(1)?)?, series.get(i)?);
    Some(after.0 - before.0)
}

impl TruthSource for TruthAngleSource {
    fn name(&self) -> &str {
        "truth-angles"
    }

    fn position_at(&self, truth_time_s: f64) -> Option<Point3<f64>> {
        let angles: Vec<f64> = (0..self.streams.len())
            .map(|i| self.stream_angle_at(AngleStream::from_index(i), truth_time_s))
            .collect::<Option<_>>()?;
        let triangulation = if let ([a, b], [az_a, el_a, az_b, el_b]) =
            (self.poses.as_slice(), angles.as_slice())
        {
            triangulate2(a, b, &[*az_a, *el_a, *az_b, *el_b])
        } else {
            let obs: Vec<AngleObservation> = angles
                .iter()
                .enumerate()
                .map(|(i, &angle_rad)| {
                    let s = AngleStream::from_index(i);
                    AngleObservation {
                        lighthouse: s.lighthouse,
                        axis: s.axis,
                        angle_rad,
                    }
                })
                .collect();
            triangulate(&self.poses, &obs)
        };
        triangulation.ok().map(|t| t.position)
    }

    fn angle_of(&self, m: &EvalMeasurement, truth_time_s: f64) -> Option<f64> {
        let &(stream, time_s, angle) = self.by_row.get(&m.row?)?;
        // The file's truth time is printed to 1e-8 s; a re-timed truth asks at other times.
        if (truth_time_s - time_s).abs() <= 1e-6 {
            Some(angle)
        } else {
            interp(self.streams.get(stream)?, truth_time_s)
        }
    }

    fn valid_window(&self) -> Option<(f64, f64)> {
        self.window
    }

    /// The longest span over the streams: the truth position at `t` is as good as its most
    /// stretched stream (take 5's truth angles exist only where the mote measured).
    fn interpolation_span_s(&self, truth_time_s: f64) -> Option<f64> {
        self.streams
            .iter()
            .map(|s| bracket_span(s, truth_time_s))
            .try_fold(0.0f64, |acc, span| span.map(|s| acc.max(s)))
    }
}

/// Truth from an OptiTrack Motive trajectory: the rigid body's position interpolated between
/// tracked frames, truth time being Motive's time of the take.
pub struct MotiveTruth {
    take: MotiveTake,
    max_gap_s: f64,
}

impl MotiveTruth {
    /// Default longest gap between two tracked frames to interpolate across (6 frames at 60 Hz).
    pub const DEFAULT_MAX_GAP_S: f64 = 0.1;

    /// A source from a take; positions across gaps longer than `max_gap_s` are unknown.
    pub fn new(take: MotiveTake, max_gap_s: f64) -> Self {
        MotiveTruth { take, max_gap_s }
    }

    /// The take.
    pub fn take(&self) -> &MotiveTake {
        &self.take
    }
}

impl TruthSource for MotiveTruth {
    fn name(&self) -> &str {
        "optitrack"
    }
    fn position_at(&self, truth_time_s: f64) -> Option<Point3<f64>> {
        self.take
            .position_at(truth_time_s, self.max_gap_s)
            .map(Point3::from)
    }
    fn valid_window(&self) -> Option<(f64, f64)> {
        Some((
            self.take.frames.first()?.time_s,
            self.take.frames.last()?.time_s,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_clamps_and_is_linear() {
        let s = [(0.0, 1.0), (1.0, 3.0), (3.0, 3.0)];
        assert_eq!(interp(&s, -1.0), Some(1.0));
        assert_eq!(interp(&s, 0.5), Some(2.0));
        assert_eq!(interp(&s, 2.0), Some(3.0));
        assert_eq!(interp(&s, 9.0), Some(3.0));
        assert_eq!(interp(&[], 0.0), None);
    }
}
