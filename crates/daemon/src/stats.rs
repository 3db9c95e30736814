//! Counters of the daemon, as kept by the pipeline and published in the status samples
//! (`lighthouse/daemon/<id>/status`, `lighthouse/gateway/<id>/status`).
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

pub use lighthouse_api::{GatewayStats, PipelineCounters, StatsSnapshot};

/// One gateway's link counters, shared between its reader task and the status publisher.
#[derive(Debug, Default)]
pub struct GatewayLink {
    /// Bytes read from the port.
    pub bytes_read: AtomicU64,
    /// Successful opens of the port.
    pub opens: AtomicU64,
    /// Failed opens and lost connections.
    pub failures: AtomicU64,
    /// Whether the port is open now.
    pub connected: AtomicBool,
    /// The forwarder role: frames put on `<prefix>/gateway/<name>/frames`.
    pub forwarded: AtomicU64,
    /// The forwarder role: frames dropped from the full buffer.
    pub forward_dropped: AtomicU64,
    /// The forwarder role: frames held now.
    pub forward_buffered: AtomicU64,
}

impl GatewayLink {
    /// A snapshot for the status sample, with the pipeline's decode counters of this
    /// gateway's bytes.
    pub fn snapshot(&self, name: &str, path: &str, decoded: GatewayCounters) -> GatewayStats {
        GatewayStats {
            name: name.to_string(),
            path: path.to_string(),
            connected: self.connected.load(Ordering::Relaxed),
            bytes_read: self.bytes_read.load(Ordering::Relaxed),
            opens: self.opens.load(Ordering::Relaxed),
            failures: self.failures.load(Ordering::Relaxed),
            frames: decoded.frames,
            crc_errors: decoded.crc_errors,
            framing_errors: decoded.framing_errors,
            radio_errors: decoded.radio_errors,
            reports: decoded.reports,
            forwarded: self.forwarded.load(Ordering::Relaxed),
            forward_dropped: self.forward_dropped.load(Ordering::Relaxed),
            forward_buffered: self.forward_buffered.load(Ordering::Relaxed),
        }
    }
}

/// The decode counters of one gateway's bytes (its share of [`PipelineCounters`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GatewayCounters {
    /// Gateway (HDLC) frames with a good CRC.
    pub frames: u64,
    /// Gateway frames with a bad CRC-16/X-25.
    pub crc_errors: u64,
    /// Other gateway framing errors (too long, truncated, bad escape).
    pub framing_errors: u64,
    /// Sniffed 802.15.4 frames that did not parse.
    pub radio_errors: u64,
    /// Sweep reports decoded.
    pub reports: u64,
}
