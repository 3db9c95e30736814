//! `lighthouse replay`: a recording written to a serial port or a fresh pseudo-terminal as
//! OpenMote gateway bytes: a recorded angle log (5-column CSV) turned into the paper's legacy
//! 9-byte frames inside OpenWSN `'P'` frames, or a raw gateway byte capture as it was read.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;

/// How fast to replay.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rate {
    /// The recording's own pace: angle logs by their mote ticks, captures at the baud rate.
    Realtime,
    /// As fast as the port takes the bytes.
    Max,
}

/// Arguments of `lighthouse replay`.
#[derive(clap::Args, Debug)]
#[command(group = clap::ArgGroup::new("recording").required(true).args(["angles", "capture"]))]
#[command(group = clap::ArgGroup::new("output").required(true).args(["serial_pty", "serial"]))]
pub struct Args {
    /// A recorded angle log (`shared/data/take5/angles.csv`), replayed as legacy frames.
    #[arg(long, value_name = "FILE")]
    pub angles: Option<PathBuf>,
    /// A raw gateway byte capture (as recorded by the daemon), replayed byte for byte.
    #[arg(long, value_name = "FILE")]
    pub capture: Option<PathBuf>,
    /// Open a fresh pseudo-terminal and print its path; point the daemon's gateway at it.
    #[arg(long)]
    pub serial_pty: bool,
    /// Also make this symlink to the pseudo-terminal (a stable path for a config file).
    #[arg(long, value_name = "PATH", requires = "serial_pty")]
    pub link: Option<PathBuf>,
    /// Write to this serial port instead.
    #[arg(long, value_name = "PATH")]
    pub serial: Option<PathBuf>,
    /// Baud rate of `--serial`, and the pace of a realtime capture replay.
    #[arg(long, default_value_t = 115_200)]
    pub baud: u32,
    /// Replay pace.
    #[arg(long, value_enum, default_value_t = Rate::Realtime)]
    pub rate: Rate,
    /// The mote's tick rate that turns the log's degrees back into ticks, Hz.
    #[arg(long, default_value_t = 10.82e6)]
    pub mote_tick_hz: f64,
    /// Seconds to wait after opening the output before the first byte (time to start a reader
    /// on the printed pty).
    #[arg(long, default_value_t = 0.0, value_name = "SECONDS")]
    pub start_delay: f64,
}

/// Where the bytes go.
enum Output {
    Port(Box<dyn serialport::SerialPort>),
    #[cfg(unix)]
    Pty {
        master: serialport::TTYPort,
        // Held open so the bytes written before a reader opens the pty are kept.
        _slave: serialport::TTYPort,
    },
}

impl Output {
    fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Output::Port(port) => port.write_all(bytes),
            #[cfg(unix)]
            Output::Pty { master, .. } => {
                // The pty write times out (100 ms) while nobody reads: keep trying.
                let mut rest = bytes;
                while !rest.is_empty() {
                    match master.write(rest) {
                        Ok(0) => return Err(std::io::ErrorKind::WriteZero.into()),
                        Ok(n) => rest = &rest[n..],
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted
                            ) => {}
                        Err(e) => return Err(e),
                    }
                }
                Ok(())
            }
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            Output::Port(port) => port.flush(),
            #[cfg(unix)]
            Output::Pty { master, .. } => master.flush(),
        }
    }
}

fn open_output(args: &Args) -> anyhow::Result<Output> {
    if let Some(path) = &args.serial {
        let port = serialport::new(path.to_string_lossy(), args.baud)
            .timeout(Duration::from_secs(5))
            .open()
            .with_context(|| format!("opening serial port {}", path.display()))?;
        return Ok(Output::Port(port));
    }
    #[cfg(unix)]
    {
        let (master, slave) = serialport::TTYPort::pair().context("opening a pseudo-terminal")?;
        let name =
            serialport::SerialPort::name(&slave).context("the pseudo-terminal has no name")?;
        if let Some(link) = &args.link {
            let _ = std::fs::remove_file(link);
            std::os::unix::fs::symlink(&name, link)
                .with_context(|| format!("creating the symlink {}", link.display()))?;
            println!(
                "lighthouse replay: writing to {name} (also {})",
                link.display()
            );
        } else {
            println!("lighthouse replay: writing to {name}");
        }
        std::io::stdout().flush().ok();
        Ok(Output::Pty {
            master,
            _slave: slave,
        })
    }
    #[cfg(not(unix))]
    anyhow::bail!("--serial-pty needs a Unix pseudo-terminal")
}

/// Sleeps until `offset_s` after `start` (no-op when that is past).
fn pace(start: Instant, offset_s: f64) {
    if !(offset_s.is_finite() && offset_s > 0.0) {
        return;
    }
    let due = start + Duration::from_secs_f64(offset_s);
    let now = Instant::now();
    if due > now {
        std::thread::sleep(due - now);
    }
}

/// Runs `lighthouse replay`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.mote_tick_hz.is_finite() && args.mote_tick_hz > 0.0) {
        anyhow::bail!("--mote-tick-hz {} is not > 0", args.mote_tick_hz);
    }
    // Read the recording before opening the output, so a bad file fails at once.
    let frames = if let Some(path) = &args.angles {
        let rows = lighthouse_data::read_angle_log(path)
            .with_context(|| format!("reading the angle log {}", path.display()))?;
        // The daemon's own encoder (its replay source uses it too): one copy of the rule.
        let (encoded, skipped) = lighthouse_data::encode_angle_log(&rows, args.mote_tick_hz)
            .with_context(|| format!("turning {} into legacy frames", path.display()))?;
        eprintln!(
            "lighthouse replay: {} rows, {} frames, {skipped} rows skipped (no angle or no ticks)",
            rows.len(),
            encoded.len(),
        );
        lighthouse_data::pace_by_ticks(encoded.iter().map(|r| r.mote_ticks), args.mote_tick_hz)
            .into_iter()
            .zip(encoded)
            .map(|(offset_s, r)| (offset_s, r.bytes))
            .collect::<Vec<_>>()
    } else if let Some(path) = &args.capture {
        let bytes = std::fs::read(path)
            .with_context(|| format!("reading the capture {}", path.display()))?;
        // A capture carries no times: at the baud rate, 10 bits a byte (8N1), in 1 KiB pieces.
        let byte_s = 10.0 / f64::from(args.baud.max(1));
        bytes
            .chunks(1024)
            .enumerate()
            .map(|(i, chunk)| (i as f64 * 1024.0 * byte_s, chunk.to_vec()))
            .collect()
    } else {
        unreachable!("clap requires --angles or --capture")
    };

    let mut output = open_output(&args)?;
    pace(Instant::now(), args.start_delay);
    let start = Instant::now();
    let mut bytes = 0u64;
    for (offset_s, frame) in &frames {
        if args.rate == Rate::Realtime {
            pace(start, *offset_s);
        }
        output.write_all(frame).context("writing gateway bytes")?;
        bytes += frame.len() as u64;
    }
    output.flush().context("flushing gateway bytes")?;
    eprintln!(
        "lighthouse replay: {} writes, {bytes} bytes in {:.2} s",
        frames.len(),
        start.elapsed().as_secs_f64()
    );
    if args.serial_pty {
        // Give the reader a moment to drain the pty before closing it (a closed pty loses what
        // is still buffered).
        std::thread::sleep(Duration::from_millis(500));
        if let Some(link) = &args.link {
            let _ = std::fs::remove_file(link);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn take5_rows_become_gateway_frames_the_decoder_reads_back() {
        let text = "azA_deg,elA_deg,azB_deg,elB_deg,mote_ticks\n\
                    90,-1000,-1000,-1000,1000000\n\
                    -1000,-1000,-1000,-1000,-1000\n\
                    -1000,-1000,-1000,100.5,1361000\n";
        let rows =
            lighthouse_data::angles::parse_angle_log(text, std::path::Path::new("t.csv")).unwrap();
        let (encoded, skipped) = lighthouse_data::encode_angle_log(&rows, 10.82e6).unwrap();
        assert_eq!((encoded.len(), skipped), (2, 1));
        let mut decoder = crate::decode::Decoder::new(false, 10.82e6);
        let mut lines = Vec::new();
        for r in &encoded {
            decoder.push(&r.bytes, |l| lines.push(l));
        }
        assert_eq!(decoder.counters().legacy, 2, "{lines:?}");
        let angle = |line: &str| -> f64 {
            line.split_whitespace()
                .find_map(|w| w.strip_prefix("angle_deg="))
                .and_then(|v| v.parse().ok())
                .unwrap_or(f64::NAN)
        };
        // One tick at 10.82 MHz is 0.002 deg of sweep: the round trip is within it.
        assert!(lines[0].contains("lh=A az sync=1000000"), "{}", lines[0]);
        assert!((angle(&lines[0]) - 90.0).abs() < 0.002, "{}", lines[0]);
        assert!(lines[1].contains("lh=B el sync=1361000"), "{}", lines[1]);
        assert!((angle(&lines[1]) - 100.5).abs() < 0.002, "{}", lines[1]);
    }
}
