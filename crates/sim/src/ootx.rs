//! The OOTX stream each station sends through the data bits of its sync pulses: a real v6
//! base-station info block (FACTS.md §2), framed by `lighthouse-proto`'s encoder, repeated
//! back to back (one bit per slot, 120 bit/s, one frame every ~3.1 s).
//!
//! The factory calibration (phase, tilt, curve, gibbous phase and magnitude per rotor) is the
//! station's `factory_calibration` (zero for an ideal pinhole), rounded to float16 as the block
//! carries it: [`transmitted_calibration`] is what a receiver decodes, and what the simulator
//! distorts the sweeps with. The accelerometer direction is the world's up expressed in the
//! station frame (what a resting accelerometer reads), scaled to i8.

use crate::error::Result;
use crate::station::StationConfig;
use lighthouse_geometry::{AxisCalibration, FactoryCalibration, LighthousePose};
use lighthouse_proto::ootx::{
    BaseStationInfo, INFO_PROTOCOL_VERSION, OotxEncoder, RotorCalibration, f16_to_f32, f32_to_f16,
};
use nalgebra::Vector3;

/// Firmware version the simulated stations claim (a v1 base-station firmware number).
pub const SIM_FIRMWARE_VERSION: u16 = 436;

/// The info block station `index` sends.
pub fn station_info(
    cfg: &StationConfig,
    index: usize,
    pose: &LighthousePose,
    world_up: [f64; 3],
) -> BaseStationInfo {
    let up = pose.rotation_world_to_lighthouse() * Vector3::from(world_up).normalize();
    let to_i8 = |v: f64| (v * 127.0).round().clamp(-127.0, 127.0) as i8;
    BaseStationInfo {
        fw_version: (SIM_FIRMWARE_VERSION << 6) | INFO_PROTOCOL_VERSION,
        id: cfg.id.unwrap_or(0x51B0_0000 | index as u32),
        fcal: cfg
            .factory_calibration
            .map_or([RotorCalibration::default(); 2], |c| {
                c.axes.map(|a| rotor(&a))
            }),
        sys_unlock_count: 0,
        hw_version: 0,
        accel_dir: [to_i8(up.x), to_i8(up.y), to_i8(up.z)],
        mode_current: index.min(2) as u8,
        sys_faults: 0,
    }
}

/// A value as the info block carries it (float16, read back as f32).
fn f16_rounded(v: f64) -> f32 {
    f16_to_f32(f32_to_f16(v as f32))
}

/// One rotor's calibration rounded to the block's float16.
fn rotor(a: &AxisCalibration) -> RotorCalibration {
    RotorCalibration {
        phase: f16_rounded(a.phase),
        tilt: f16_rounded(a.tilt),
        curve: f16_rounded(a.curve),
        gibphase: f16_rounded(a.gibphase),
        gibmag: f16_rounded(a.gibmag),
    }
}

/// The calibration a receiver decodes from the info block `info` (float16 values), the one the
/// simulated sweeps are distorted with.
pub fn transmitted_calibration(info: &BaseStationInfo) -> FactoryCalibration {
    FactoryCalibration::from_rotors(&info.fcal)
}

/// The repeating OOTX bit sequence of station `index` (one bit per slot).
pub fn station_ootx_bits(
    cfg: &StationConfig,
    index: usize,
    pose: &LighthousePose,
    world_up: [f64; 3],
) -> Result<Vec<bool>> {
    Ok(OotxEncoder::for_info(&station_info(cfg, index, pose, world_up)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use lighthouse_proto::ootx::OotxDecoder;

    #[test]
    fn the_stream_decodes_to_the_info_block() {
        let cfg = StationConfig::looking_at([0.0, 0.0, 1.0], [0.0, 1.0, 1.0]);
        let pose = cfg.pose(1, [0.0, 0.0, 1.0]).unwrap();
        let bits = station_ootx_bits(&cfg, 1, &pose, [0.0, 0.0, 1.0]).unwrap();
        let info = station_info(&cfg, 1, &pose, [0.0, 0.0, 1.0]);
        // looking horizontally along +y with z up: up is the station's +y
        assert_eq!(info.accel_dir, [0, 127, 0]);
        assert_eq!(info.mode_current, 1);
        // start mid-stream, as a mote that just arrived: the decoder still finds whole frames
        let mut decoder = OotxDecoder::new();
        let mut frames = 0;
        for &bit in bits
            .iter()
            .cycle()
            .skip(bits.len() / 3)
            .take(bits.len() * 3)
        {
            if let Some(frame) = decoder.push_bit(bit) {
                assert_eq!(frame.unwrap().info().unwrap(), info);
                frames += 1;
            }
        }
        assert!(frames >= 2, "{frames} frames");
    }
}
