//! Bench of the whole host pipeline without network: gateway bytes ('P' frames with framed
//! 802.15.4 reports of many motes) in -> decode -> mote table -> tracker -> pose (and angle) JSON
//! serialised. Prints reports/s on one core per tracker, and the bytes per tracked mote measured
//! with a counting allocator.
//!
//! `cargo bench -p lighthoused --bench pipeline`
#![allow(clippy::field_reassign_with_default)]
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, Ordering};

use divan::counter::ItemsCount;
use lighthouse_geometry::{LighthousePose, project};
use lighthouse_proto::Axis;
use lighthouse_proto::gateway::encode_sniffer;
use lighthouse_proto::mac;
use lighthouse_proto::pulse::angle_rad_to_sweep_ticks;
use lighthouse_proto::radio::framed;
use lighthouse_proto::report::{Record, ReportRepr};
use lighthoused::config::Config;
use lighthoused::{AnglesEvent, MoteId, Pipeline, PoseEvent, Sink};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

/// Counts live heap bytes (to measure the memory of a tracked mote).
struct Counting;

static LIVE: AtomicIsize = AtomicIsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts sizes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LIVE.fetch_add(layout.size() as isize, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size() as isize, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

const TICK_HZ: f64 = 10.82e6;
const SLOT_TICKS: f64 = TICK_HZ / 120.0;
const MOTES: u64 = 1000;
const ROUNDS: u32 = 20;

/// Two lighthouses 0.5 m apart at 1 m height looking at (0, 0.6, 0.9).
fn poses() -> Vec<LighthousePose> {
    let target = Vector3::new(0.0, 0.6, 0.9);
    [-0.25, 0.25]
        .iter()
        .map(|&x| {
            let c = Vector3::new(x, 0.0, 1.0);
            // Lighthouse frame: z forward (to the target), x right, y down.
            let z = (target - c).normalize();
            let x_axis = z.cross(&Vector3::z()).normalize();
            let y_axis = z.cross(&x_axis);
            let r = Matrix3::from_rows(&[x_axis.transpose(), y_axis.transpose(), z.transpose()]);
            let r = Rotation3::from_matrix(&r).into_inner();
            LighthousePose::new(r, Point3::from(c)).expect("a rotation")
        })
        .collect()
}

/// `ROUNDS` rounds of four reports (one framed frame a round) for each of `MOTES` motes
/// spread around the target, interleaved as a gateway would deliver them.
fn gateway_bytes(poses: &[LighthousePose]) -> (Vec<u8>, u64) {
    let mut out = Vec::new();
    let mut reports = 0;
    let mut psdu = [0u8; 127];
    let mut frame = [0u8; 400];
    for r in 0..ROUNDS {
        for m in 0..MOTES {
            let a = m as f64 * 0.618;
            let p = Point3::new(
                0.1 * a.cos(),
                0.6 + 0.05 * (a * 0.7).sin(),
                0.9 + 0.1 * a.sin(),
            );
            let mut records = Vec::with_capacity(4);
            for (i, (l, axis)) in [
                (0, Axis::Azimuth),
                (0, Axis::Elevation),
                (1, Axis::Azimuth),
                (1, Axis::Elevation),
            ]
            .into_iter()
            .enumerate()
            {
                let (az, el) = project(&poses[l], &p).expect("in front");
                let angle = if axis == Axis::Azimuth { az } else { el };
                let slot = f64::from(r * 4 + i as u32);
                records.push(Record::Report(ReportRepr {
                    lighthouse: l as u8,
                    axis,
                    sync_ticks: (1e6 + slot * SLOT_TICKS) as u32,
                    sweep_ticks: angle_rad_to_sweep_ticks(angle, TICK_HZ),
                    ootx_bit: None,
                }));
            }
            let mac = mac::Repr::broadcast_data(0xCAFE, 0x1415_9200_0000_0000 + m, r as u8);
            let n = framed::emit(&mac, &records, &mut psdu).expect("fits");
            let k = encode_sniffer(1, &psdu[..n], 11, &mut frame).expect("fits");
            out.extend_from_slice(&frame[..k]);
            reports += 4;
        }
    }
    (out, reports)
}

/// Consumes the JSON like a publisher would (counts its bytes).
#[derive(Default)]
struct CountingSink {
    json_bytes: usize,
    poses: usize,
    /// Whether measurements are encoded (`zenoh.publish_angles`).
    angles: bool,
    buf: Vec<u8>,
}

impl CountingSink {
    fn new(c: &Config) -> CountingSink {
        CountingSink {
            angles: c.zenoh.publish_angles,
            ..CountingSink::default()
        }
    }
}

/// Encodes what the daemon publishes (poses, and measurements when `angles`), as its engine
/// does, into a reused buffer.
impl Sink for CountingSink {
    fn pose(&mut self, pose: &PoseEvent<'_>) {
        self.buf.clear();
        lighthoused::encode::pose(&mut self.buf, pose);
        self.json_bytes += self.buf.len();
        self.poses += 1;
    }
    fn angles(&mut self, angles: &AnglesEvent<'_>) {
        if self.angles {
            self.buf.clear();
            lighthoused::encode::angles(&mut self.buf, angles);
            self.json_bytes += self.buf.len();
        }
    }
}

fn config(tracker: &str, angles: bool) -> Config {
    let mut c = Config::default();
    c.tracking.tracker = tracker.parse().expect("tracker kind");
    c.tracking.clock = lighthoused::config::ClockMode::Fixed;
    c.zenoh.publish_angles = angles;
    c.motes.max_motes = MOTES as usize * 2;
    // These figures are of tracking: every address admitted on its first report, no rate limit
    // (the admission's own cost is the `flood_new_addresses` / `admit_new_motes` benches).
    c.motes.admission_reports = 0;
    c.motes.admission_rate_per_s = 1e9;
    c.motes.admission_burst = 1_000_000;
    c
}

fn pipeline(c: &Config) -> Pipeline {
    let mut p = Pipeline::new(&c.pipeline(), poses()).expect("pipeline");
    p.add_gateway("bench", MoteId::Extended(1), false);
    p
}

/// Bytes in -> pose JSON out, `latest` / `fresh-dlt` / `ekf`, poses only or poses + angles.
#[divan::bench(args = ["latest", "fresh-dlt", "ekf"], consts = [false, true], sample_count = 10)]
fn bytes_to_json<const ANGLES: bool>(bencher: divan::Bencher, tracker: &str) {
    let poses = poses();
    let (bytes, reports) = gateway_bytes(&poses);
    let c = config(tracker, ANGLES);
    bencher
        .counter(ItemsCount::new(reports))
        .with_inputs(|| pipeline(&c))
        .bench_local_values(|mut p| {
            let mut sink = CountingSink::new(&c);
            for chunk in bytes.chunks(4096) {
                p.push(0, chunk, 1, &mut sink);
            }
            assert!(sink.poses > 0);
            (p, sink.json_bytes)
        });
}

/// Memory of a tracked mote: live heap bytes after 10,000 motes are in the table, per mote.
fn bytes_per_mote() {
    for (tracker, clock) in [
        ("latest", lighthoused::config::ClockMode::Fixed),
        ("fresh-dlt", lighthoused::config::ClockMode::Estimate),
        ("ekf", lighthoused::config::ClockMode::Estimate),
    ] {
        let mut c = config(tracker, true);
        c.tracking.clock = clock;
        c.motes.max_motes = 20_000;
        let poses = poses();
        let mut p = pipeline(&c);
        let mut sink = CountingSink::new(&c);
        // One round per mote first (table growth happens here), then measure 10,000 more (two
        // rounds each, the input built before the measurement).
        let (warm, _) = gateway_bytes(&poses);
        p.push(0, &warm, 1, &mut sink);
        let more = genuine_new_motes(10_000, 0x2000_0000_0000_0000);
        let before = LIVE.load(Ordering::Relaxed);
        let count = p.mote_count();
        p.push(0, &more, 2, &mut sink);
        let added = p.mote_count() - count;
        let after = LIVE.load(Ordering::Relaxed);
        let per_mote = (after - before) as f64 / added as f64;
        let inline: usize = p
            .motes()
            .filter_map(|id| p.mote_state(id))
            .map(|s| s.bytes)
            .sum::<usize>()
            / p.mote_count();
        println!(
            "bytes per tracked mote ({tracker}, clock {clock:?}): {per_mote:.0} B measured by the allocator \
             (incl. hash-map growth), {inline} B inline estimate; {added} motes added"
        );
    }
}

/// CPU time of this thread (user + system), seconds, from /proc (10 ms resolution): the
/// machine may be shared, so wall-clock medians understate what one core does.
fn thread_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// Reports per CPU-second of one core: the byte stream run through fresh pipelines for about
/// two CPU seconds per tracker.
fn reports_per_cpu_second() {
    let poses = poses();
    let (bytes, reports) = gateway_bytes(&poses);
    for tracker in ["latest", "fresh-dlt", "ekf"] {
        for angles in [false, true] {
            let c = config(tracker, angles);
            let Some(start) = thread_cpu_s() else {
                println!("no /proc/thread-self/stat: CPU-time figure skipped");
                return;
            };
            let wall = std::time::Instant::now();
            let mut runs = 0u64;
            let mut json = 0usize;
            while thread_cpu_s().unwrap_or(start) - start < 2.0 {
                let mut p = pipeline(&c);
                let mut sink = CountingSink::new(&c);
                for chunk in bytes.chunks(4096) {
                    p.push(0, chunk, 1, &mut sink);
                }
                json += sink.json_bytes;
                runs += 1;
            }
            let cpu = thread_cpu_s().unwrap_or(start) - start;
            let n = runs * reports;
            println!(
                "{tracker:>9}, angles {angles:>5}: {:.0} reports per CPU second ({:.0} per wall second; {n} reports, {} JSON bytes)",
                n as f64 / cpu,
                n as f64 / wall.elapsed().as_secs_f64(),
                json
            );
        }
    }
}

/// `n` frames, each from a new address (`base + i`) with one report of random ticks: a flood
/// of spoofed addresses.
fn flood_bytes(n: u64, base: u64) -> Vec<u8> {
    let mut out = Vec::new();
    let mut psdu = [0u8; 127];
    let mut frame = [0u8; 400];
    let mut x = 0x2545_f491_4f6c_dd1du64;
    for i in 0..n {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let records = [Record::Report(ReportRepr {
            lighthouse: (x & 1) as u8,
            axis: Axis::Azimuth,
            sync_ticks: (x >> 16) as u32,
            sweep_ticks: 40_000 + (x >> 50) as u32,
            ootx_bit: None,
        })];
        let mac = mac::Repr::broadcast_data(0xCAFE, base + i, (i & 0xff) as u8);
        let len = framed::emit(&mac, &records, &mut psdu).expect("fits");
        let k = encode_sniffer(1, &psdu[..len], 11, &mut frame).expect("fits");
        out.extend_from_slice(&frame[..k]);
    }
    out
}

/// Two rounds of genuine reports for each of `n` new motes (`base + i`) at one point: each is
/// admitted on its second round's third report (three consistent steps) with the default
/// admission rule, on its first report with `admission_reports = 0`.
fn genuine_new_motes(n: u64, base: u64) -> Vec<u8> {
    let poses = poses();
    let target = Point3::new(0.0, 0.6, 0.9);
    let mut out = Vec::new();
    let mut psdu = [0u8; 127];
    let mut frame = [0u8; 400];
    for r in 0..2u32 {
        for m in 0..n {
            let records: Vec<Record> = [
                (0, Axis::Azimuth),
                (0, Axis::Elevation),
                (1, Axis::Azimuth),
                (1, Axis::Elevation),
            ]
            .iter()
            .enumerate()
            .map(|(i, &(l, axis))| {
                let (az, el) = project(&poses[l], &target).expect("in front");
                Record::Report(ReportRepr {
                    lighthouse: l as u8,
                    axis,
                    sync_ticks: (1e6 + f64::from(r * 4 + i as u32) * SLOT_TICKS) as u32,
                    sweep_ticks: angle_rad_to_sweep_ticks(
                        if axis == Axis::Azimuth { az } else { el },
                        TICK_HZ,
                    ),
                    ootx_bit: None,
                })
            })
            .collect();
            let mac = mac::Repr::broadcast_data(0xCAFE, base + m, r as u8);
            let len = framed::emit(&mac, &records, &mut psdu).expect("fits");
            let k = encode_sniffer(1, &psdu[..len], 11, &mut frame).expect("fits");
            out.extend_from_slice(&frame[..k]);
        }
    }
    out
}

/// A pipeline with the default admission (unlimited rate) and `tracked` motes in its table.
fn pipeline_with_table(tracked: u64) -> Pipeline {
    let mut c = Config::default();
    c.tracking.clock = lighthoused::config::ClockMode::Fixed;
    c.motes.max_motes = 8192;
    c.motes.admission_rate_per_s = 1e9;
    c.motes.admission_burst = 1_000_000;
    // 5,000 motes joining within one round need more candidate slots than a real joining rate
    c.motes.candidate_slots = 65_536;
    let mut p = Pipeline::new(&c.pipeline(), poses()).expect("pipeline");
    p.add_gateway("bench", MoteId::Extended(1), false);
    let mut sink = CountingSink::new(&c);
    p.push(
        0,
        &genuine_new_motes(tracked, 0x3000_0000_0000_0000),
        1,
        &mut sink,
    );
    assert_eq!(p.mote_count() as u64, tracked);
    p
}

/// Pushes `bytes` into a pipeline with `tracked` motes, `items` counted; `added` motes more
/// must be in its table after.
fn bench_arrivals(bencher: divan::Bencher, tracked: u64, bytes: &[u8], items: usize, added: u64) {
    bencher
        .counter(ItemsCount::new(items))
        .with_inputs(|| pipeline_with_table(tracked))
        .bench_local_values(|mut p| {
            let mut sink = CountingSink::new(&Config::default());
            for chunk in bytes.chunks(4096) {
                p.push(0, chunk, 2, &mut sink);
            }
            assert_eq!(p.mote_count() as u64, tracked + added);
            p
        });
}

/// New-address cost: 20,000 frames, each from a new spoofed address with one random report
/// (held as a candidate, never admitted), into a table of 0 or 4,000 tracked motes. Items =
/// new addresses.
#[divan::bench(args = [0, 4000], sample_count = 10)]
fn flood_new_addresses(bencher: divan::Bencher, tracked: u64) {
    let bytes = flood_bytes(20_000, 0x5000_0000_0000_0000);
    bench_arrivals(bencher, tracked, &bytes, 20_000, 0);
}

/// Admission cost: 1,000 genuine new motes (two rounds each, admitted, tracker built, held
/// reports replayed), into a table of 0 or 4,000 tracked motes. Items = admitted motes.
#[divan::bench(args = [0, 4000], sample_count = 10)]
fn admit_new_motes(bencher: divan::Bencher, tracked: u64) {
    let bytes = genuine_new_motes(1000, 0x6000_0000_0000_0000);
    bench_arrivals(bencher, tracked, &bytes, 1000, 1000);
}
fn main() {
    bytes_per_mote();
    reports_per_cpu_second();
    divan::main();
}
