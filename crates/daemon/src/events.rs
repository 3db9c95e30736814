//! What the pipeline hands its [`crate::Sink`]: typed events borrowing the pipeline's state
//! (nothing is formatted there). `crate::encode` writes them as the published JSON; a test
//! or a bench reads them directly.
use lighthouse_geometry::LighthousePose;
use lighthouse_proto::Axis;

use crate::MoteId;
use crate::sample::SampleTime;
use crate::table::LastPose;

/// A name the samples carry (a tracker's, a gateway's), with its JSON string literal made
/// once (the encoder copies it into every sample).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Name {
    text: Box<str>,
    json: Box<[u8]>,
}

impl Name {
    /// The name `text`.
    pub fn new(text: &str) -> Name {
        Name {
            text: text.into(),
            json: serde_json::to_vec(text)
                .unwrap_or_else(|_| b"\"\"".to_vec())
                .into_boxed_slice(),
        }
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        &self.text
    }

    /// The JSON string literal, quotes included.
    pub fn json(&self) -> &[u8] {
        &self.json
    }
}

/// A fix of one mote (the content of a [`crate::PoseSample`]).
#[derive(Clone, Copy)]
pub struct PoseEvent<'a> {
    /// Whose.
    pub mote: MoteId,
    pub(crate) last: &'a LastPose,
    /// The tracker that produced it.
    pub tracker: &'a Name,
    /// The gateway (or source) the measurement came through.
    pub gateway: &'a Name,
    pub(crate) poses: &'a [LighthousePose],
}

impl PoseEvent<'_> {
    /// Sequence number of the mote's fixes.
    pub fn seq(&self) -> u64 {
        self.last.seq
    }

    /// Position, metres (world frame of the lighthouse poses).
    pub fn position_m(&self) -> [f64; 3] {
        self.last.fix.fix().position_m
    }
}

impl std::fmt::Debug for PoseEvent<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PoseEvent")
            .field("mote", &self.mote)
            .field("seq", &self.seq())
            .field("position_m", &self.position_m())
            .field("tracker", &self.tracker)
            .field("gateway", &self.gateway)
            .finish()
    }
}

/// One decoded measurement (the content of a [`crate::AnglesSample`]).
#[derive(Debug, Clone, Copy)]
pub struct AnglesEvent<'a> {
    /// Whose.
    pub mote: MoteId,
    /// Sequence number of the mote's measurements.
    pub seq: u64,
    /// When the laser crossed the mote.
    pub time: SampleTime,
    /// Lighthouse index (0 = A).
    pub lighthouse: u8,
    /// Which sweep.
    pub axis: Axis,
    /// The angle, radians.
    pub angle_rad: f64,
    /// Ticks from sync to laser.
    pub sweep_ticks: u32,
    /// The gateway (or source) it came through.
    pub gateway: &'a Name,
}
