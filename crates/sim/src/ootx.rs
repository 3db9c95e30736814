//! The OOTX stream each station sends through the data bits of its sync pulses.
//! TEMPORARY: waits for lighthouse-proto's `ootx` encoder (the bits are all zero until then).

use crate::error::Result;
use crate::station::StationConfig;
use lighthouse_geometry::LighthousePose;

/// The repeating OOTX bit sequence of station `index` (one bit per slot).
pub fn station_ootx_bits(
    _cfg: &StationConfig,
    _index: usize,
    _pose: &LighthousePose,
    _world_up: [f64; 3],
) -> Result<Vec<bool>> {
    Ok(vec![false])
}
