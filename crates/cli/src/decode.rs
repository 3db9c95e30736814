//! `lighthouse decode`: gateway bytes (a capture file or a serial port) -> HDLC `'P'` frames ->
//! 802.15.4 frames -> reports and base-station info blocks, one line each, then the counters of
//! good and bad frames.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use lighthouse_proto::gateway::{GatewayFrame, StreamDecoder};
use lighthouse_proto::radio::{FcsMode, RadioFrame};
use lighthouse_proto::report::{Record, StationInfoRepr};
use lighthouse_proto::{Axis, pulse};

/// Arguments of `lighthouse decode`.
#[derive(clap::Args, Debug)]
#[command(group = clap::ArgGroup::new("input").required(true).args(["file", "serial"]))]
pub struct Args {
    /// A raw gateway byte capture (as recorded by the daemon or `lighthouse sim`); `-` = stdin.
    pub file: Option<PathBuf>,
    /// Read a serial port (or pty) instead, e.g. `/dev/ttyUSB0`.
    #[arg(long, value_name = "PATH")]
    pub serial: Option<PathBuf>,
    /// Baud rate of `--serial` (8N1).
    #[arg(long, default_value_t = 115_200)]
    pub baud: u32,
    /// Check the 802.15.4 FCS (off by default: the OpenWSN sniffer's 2 trailing bytes are stale).
    #[arg(long)]
    pub check_fcs: bool,
    /// The motes' tick rate, Hz, to print sweep angles in degrees.
    #[arg(long, default_value_t = 10.82e6)]
    pub tick_hz: f64,
    /// Print only the counters, not every frame.
    #[arg(long, short)]
    pub quiet: bool,
    /// Stop reading `--serial` after this many seconds (default: until the port closes).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
}

/// Counters of one decode run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Bytes read.
    pub bytes: u64,
    /// Good HDLC frames of any type.
    pub frames: u64,
    /// Frames the gateway decoder refused (bad CRC, too long, malformed).
    pub bad_frames: u64,
    /// `'P'` sniffer frames.
    pub sniffed: u64,
    /// Sniffed PSDUs that are no radio frame we know (bad FCS, truncated, unknown version).
    pub bad_radio: u64,
    /// Legacy 9-byte reports.
    pub legacy: u64,
    /// Legacy IMU packets.
    pub legacy_imu: u64,
    /// Framed 802.15.4 data frames.
    pub framed: u64,
    /// Report records inside framed frames.
    pub reports: u64,
    /// IMU records inside framed frames.
    pub imu: u64,
    /// Base-station info records (decoded OOTX blocks) inside framed frames.
    pub station_info: u64,
    /// Records of unknown type (skipped) or malformed records.
    pub bad_records: u64,
    /// Status, data, log and unknown gateway frames.
    pub other: u64,
}

impl std::fmt::Display for Counters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "bytes={} frames={} bad_frames={} sniffed={} bad_radio={} legacy={} legacy_imu={} \
             framed={} reports={} imu={} station_info={} bad_records={} other={}",
            self.bytes,
            self.frames,
            self.bad_frames,
            self.sniffed,
            self.bad_radio,
            self.legacy,
            self.legacy_imu,
            self.framed,
            self.reports,
            self.imu,
            self.station_info,
            self.bad_records,
            self.other
        )
    }
}

/// Gateway bytes in, printed lines and counters out.
pub struct Decoder {
    stream: StreamDecoder,
    fcs: FcsMode,
    tick_hz: f64,
    counters: Counters,
}

fn lighthouse_name(index: u8) -> String {
    if index < 26 {
        char::from(b'A' + index).to_string()
    } else {
        index.to_string()
    }
}

fn axis_name(axis: Axis) -> &'static str {
    match axis {
        Axis::Azimuth => "az",
        Axis::Elevation => "el",
    }
}

/// One base station's info block on one line: identity, then each rotor's factory calibration
/// (radians, as OOTX sends them).
fn station_info_line(mote: &str, seq: &str, s: &StationInfoRepr) -> String {
    let i = &s.info;
    let mut line = format!(
        "station-info mote={mote} seq={seq} lh={} id={:08x} fw={} proto={} hw={} mode={} \
         faults={} unlock={} accel={},{},{}",
        lighthouse_name(s.lighthouse),
        i.id,
        i.firmware_version(),
        i.protocol_version(),
        i.hw_version,
        lighthouse_name(i.mode_current),
        i.sys_faults,
        i.sys_unlock_count,
        i.accel_dir[0],
        i.accel_dir[1],
        i.accel_dir[2],
    );
    for (axis, c) in i.fcal.iter().enumerate() {
        line.push_str(&format!(
            " fcal{axis}=phase:{},tilt:{},curve:{},gibphase:{},gibmag:{}",
            c.phase, c.tilt, c.curve, c.gibphase, c.gibmag
        ));
    }
    line
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

impl Decoder {
    /// A decoder; `check_fcs` checks the 802.15.4 FCS, `tick_hz` converts sweeps to degrees.
    pub fn new(check_fcs: bool, tick_hz: f64) -> Self {
        Decoder {
            stream: StreamDecoder::new(),
            fcs: if check_fcs {
                FcsMode::Check
            } else {
                FcsMode::Ignore
            },
            tick_hz,
            counters: Counters::default(),
        }
    }

    /// The counters so far.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Decodes a chunk of bytes (any chunking); each frame, report and error becomes one line
    /// passed to `line`.
    pub fn push(&mut self, bytes: &[u8], mut line: impl FnMut(String)) {
        self.counters.bytes += bytes.len() as u64;
        let fcs = self.fcs;
        let tick_hz = self.tick_hz;
        let mut counters = self.counters;
        let angle = |sweep: u32| pulse::sweep_ticks_to_angle_rad(sweep, tick_hz).to_degrees();
        self.stream.push(bytes, |frame| {
            let frame = match frame {
                Ok(frame) => frame,
                Err(err) => {
                    counters.bad_frames += 1;
                    line(format!("bad-frame {err}"));
                    return;
                }
            };
            counters.frames += 1;
            match frame {
                GatewayFrame::Sniffer(sniffed) => {
                    counters.sniffed += 1;
                    match RadioFrame::parse(sniffed.psdu, fcs) {
                        Err(err) => {
                            counters.bad_radio += 1;
                            line(format!(
                                "bad-radio ch={} {err} psdu={}",
                                sniffed.channel,
                                hex(sniffed.psdu)
                            ));
                        }
                        Ok(RadioFrame::Legacy(r)) => {
                            counters.legacy += 1;
                            let sweep = r.laser_ticks.wrapping_sub(r.sync_ticks);
                            line(format!(
                                "legacy ch={} lh={} {} sync={} laser={} sweep={} angle_deg={:.4}",
                                sniffed.channel,
                                lighthouse_name(r.lighthouse),
                                axis_name(r.axis),
                                r.sync_ticks,
                                r.laser_ticks,
                                sweep,
                                angle(sweep)
                            ));
                        }
                        Ok(RadioFrame::LegacyImu(imu)) => {
                            counters.legacy_imu += 1;
                            line(format!(
                                "legacy-imu ch={} accel={:?} gyro={:?} ticks={}",
                                sniffed.channel, imu.accel, imu.gyro, imu.ticks
                            ));
                        }
                        Ok(RadioFrame::Framed { mac, payload }) => {
                            counters.framed += 1;
                            let mote = mac.src_addr.to_string();
                            let seq = mac
                                .sequence_number
                                .map(|s| s.to_string())
                                .unwrap_or_else(|| "-".into());
                            for record in payload.records() {
                                match record {
                                    Ok(Record::Report(r)) => {
                                        counters.reports += 1;
                                        let ootx = match r.ootx_bit {
                                            Some(true) => " ootx=1",
                                            Some(false) => " ootx=0",
                                            None => "",
                                        };
                                        line(format!(
                                            "report mote={mote} seq={seq} lh={} {} sync={} sweep={} angle_deg={:.4}{ootx}",
                                            lighthouse_name(r.lighthouse),
                                            axis_name(r.axis),
                                            r.sync_ticks,
                                            r.sweep_ticks,
                                            angle(r.sweep_ticks)
                                        ));
                                    }
                                    Ok(Record::Imu(imu)) => {
                                        counters.imu += 1;
                                        line(format!(
                                            "imu mote={mote} seq={seq} accel={:?} gyro={:?} ticks={}",
                                            imu.accel, imu.gyro, imu.ticks
                                        ));
                                    }
                                    Ok(Record::StationInfo(info)) => {
                                        counters.station_info += 1;
                                        line(station_info_line(&mote, &seq, &info));
                                    }
                                    Ok(Record::Unknown { kind }) => {
                                        counters.bad_records += 1;
                                        line(format!(
                                            "unknown-record mote={mote} seq={seq} type={kind}"
                                        ));
                                    }
                                    Err(err) => {
                                        counters.bad_records += 1;
                                        line(format!("bad-record mote={mote} seq={seq} {err}"));
                                        break;
                                    }
                                }
                            }
                        }
                    }
                }
                GatewayFrame::Status(body) => {
                    counters.other += 1;
                    line(format!("status {}", hex(body)));
                }
                GatewayFrame::Data(body) => {
                    counters.other += 1;
                    line(format!("data {}", hex(body)));
                }
                GatewayFrame::Log { level, text } => {
                    counters.other += 1;
                    line(format!(
                        "log {} {}",
                        char::from(level),
                        String::from_utf8_lossy(text).trim_end()
                    ));
                }
                GatewayFrame::Unknown { kind, body } => {
                    counters.other += 1;
                    line(format!("unknown-frame type=0x{kind:02x} {}", hex(body)));
                }
            }
        });
        self.counters = counters;
    }
}

/// Runs `lighthouse decode`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut decoder = Decoder::new(args.check_fcs, args.tick_hz);
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut write_error = None;
    let quiet = args.quiet;
    let mut feed = |decoder: &mut Decoder, bytes: &[u8]| {
        decoder.push(bytes, |l| {
            if !quiet
                && write_error.is_none()
                && let Err(e) = writeln!(out, "{l}")
            {
                write_error = Some(e);
            }
        });
    };
    let mut buf = vec![0u8; 64 * 1024];
    if let Some(path) = &args.serial {
        let mut port = serialport::new(path.to_string_lossy(), args.baud)
            .timeout(Duration::from_millis(100))
            .open()
            .with_context(|| format!("opening serial port {}", path.display()))?;
        let deadline = args
            .duration
            .map(|s| Instant::now() + Duration::from_secs_f64(s));
        loop {
            if deadline.is_some_and(|d| Instant::now() >= d) {
                break;
            }
            match port.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => feed(&mut decoder, &buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                // A pty whose other end closed reads EIO (or EPIPE): the end of the stream.
                Err(e) if matches!(e.raw_os_error(), Some(5) | Some(32)) => break,
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => break,
                Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
            }
        }
    } else if let Some(path) = &args.file {
        let mut input: Box<dyn Read> = if path.as_os_str() == "-" {
            Box::new(std::io::stdin().lock())
        } else {
            Box::new(
                std::fs::File::open(path)
                    .with_context(|| format!("opening capture {}", path.display()))?,
            )
        };
        loop {
            let n = input
                .read(&mut buf)
                .with_context(|| format!("reading {}", path.display()))?;
            if n == 0 {
                break;
            }
            feed(&mut decoder, &buf[..n]);
        }
    }
    out.flush().ok();
    if let Some(e) = write_error
        && e.kind() != std::io::ErrorKind::BrokenPipe
    {
        return Err(e).context("writing to stdout");
    }
    eprintln!("lighthouse decode: {}", decoder.counters());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use lighthouse_sim::{Scenario, Simulation};

    fn sim_bytes(seconds: f64) -> Vec<u8> {
        let mut sim = Simulation::new(Scenario::swarm(2), 1).unwrap();
        let mut bytes = Vec::new();
        while sim.sim_time_s() < seconds {
            bytes.extend(sim.next_chunk(0.1).gateway_bytes);
        }
        bytes
    }

    fn decode(bytes: &[u8], chunk: usize) -> (Counters, Vec<String>) {
        let mut decoder = Decoder::new(false, 10.82e6);
        let mut lines = Vec::new();
        for piece in bytes.chunks(chunk) {
            decoder.push(piece, |l| lines.push(l));
        }
        (decoder.counters(), lines)
    }

    #[test]
    fn simulated_gateway_bytes_decode_to_reports_of_both_motes() {
        let bytes = sim_bytes(1.0);
        let (c, lines) = decode(&bytes, 4096);
        assert_eq!(c.bytes, bytes.len() as u64);
        assert!(c.framed > 10, "{c}");
        assert!(c.reports >= c.framed, "{c}");
        assert_eq!((c.bad_frames, c.bad_radio, c.bad_records), (0, 0, 0), "{c}");
        let motes: std::collections::BTreeSet<&str> = lines
            .iter()
            .filter_map(|l| l.split_whitespace().find_map(|w| w.strip_prefix("mote=")))
            .collect();
        assert_eq!(motes.len(), 2, "{motes:?}");
        // Any chunking gives the same lines.
        let (c1, lines1) = decode(&bytes, 1);
        assert_eq!((c1, lines1), (c, lines));
    }

    #[test]
    fn station_info_records_print_on_one_line() {
        use lighthouse_proto::ootx::{BaseStationInfo, RotorCalibration};
        use lighthouse_proto::{gateway, mac, radio::framed};
        let mut info = BaseStationInfo {
            fw_version: (436 << 6) | 6,
            id: 0x51B0_0001,
            hw_version: 9,
            accel_dir: [0, 127, -1],
            mode_current: 1,
            ..BaseStationInfo::default()
        };
        info.fcal[0] = RotorCalibration {
            phase: 0.0625,
            tilt: -0.5,
            curve: 0.25,
            gibphase: 1.25,
            gibmag: -0.125,
        };
        let record = Record::StationInfo(StationInfoRepr {
            lighthouse: 1,
            info,
        });
        let mut psdu = [0u8; 127];
        let n = framed::emit(
            &mac::Repr::broadcast_data(0xCAFE, 0x0123_4567_89AB_CDEF, 9),
            &[record],
            &mut psdu,
        )
        .unwrap();
        let mut wire = [0u8; 512];
        let m = gateway::encode_sniffer(1, &psdu[..n], 11, &mut wire).unwrap();
        let (c, lines) = decode(&wire[..m], 5);
        assert_eq!((c.station_info, c.bad_records, c.reports), (1, 0, 0), "{c}");
        assert_eq!(
            lines,
            [
                "station-info mote=0123456789abcdef seq=9 lh=B id=51b00001 fw=436 proto=6 hw=9 \
                 mode=B faults=0 unlock=0 accel=0,127,-1 \
                 fcal0=phase:0.0625,tilt:-0.5,curve:0.25,gibphase:1.25,gibmag:-0.125 \
                 fcal1=phase:0,tilt:0,curve:0,gibphase:0,gibmag:0"
            ]
        );
    }

    #[test]
    fn garbage_and_a_bit_flip_are_counted_and_decoding_goes_on() {
        let clean = sim_bytes(1.0);
        let (good, _) = decode(&clean, 4096);
        let mut dirty = vec![0x7e, 0x50, 0x01, 0x02, 0x7e, 0xff, 0x00];
        dirty.extend_from_slice(&clean);
        let middle = 7 + clean.len() / 2;
        dirty[middle] ^= 0x04;
        let (c, lines) = decode(&dirty, 333);
        assert!(
            c.bad_frames >= 2,
            "the garbage frame and the flipped one: {c}"
        );
        assert!(
            lines.iter().any(|l| l.starts_with("bad-frame")),
            "errors are printed"
        );
        // At most the flipped frame (and its neighbour if the flip hit a flag) is lost.
        assert!(c.framed + 2 >= good.framed, "{c} vs {good}");
    }
}
