//! Swarm throughput: 1,000 motes x 60 s of simulated time through the real firmware and the
//! virtual OpenMote; prints the wall time, the speed-up over real time and the allocations made.
//!
//! `cargo run --release -p lighthouse-sim --example swarm [-- MOTES SECONDS THREADS CHANNELS BATCH]`
//!
//! CHANNELS (default 1) spreads the motes over that many 802.15.4 channels, one OpenMote each;
//! BATCH (default: the firmware's 4 per frame, sent after one slot) is the reports per frame,
//! with a batch age of BATCH / 2 slots.

use lighthouse_sim::{Scenario, SimOptions, SimOutput, Simulation};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Counts allocations, to show the simulation loop does not allocate per edge or per slot.
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn main() {
    let mut args = std::env::args().skip(1);
    let motes: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1000);
    let seconds: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(60.0);
    let threads: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });

    let channels: u8 = args
        .next()
        .and_then(|a| a.parse().ok())
        .unwrap_or(1)
        .clamp(1, 16);
    let batch: Option<u8> = args
        .next()
        .and_then(|a| a.parse::<u8>().ok())
        .map(|b| b.clamp(1, 8));

    let mut scenario = Scenario::swarm(motes);
    scenario.radio.extra_channels = (1..channels).map(|k| 11 + k).collect();
    if let Some(batch) = batch {
        scenario.firmware.reports_per_frame = batch;
        scenario.firmware.max_report_age_us = Some((8_333 * u32::from(batch)).div_ceil(2));
    }
    let batch = scenario.firmware.reports_per_frame;
    let options = SimOptions {
        record_truth: false,
        threads,
    };
    let mut sim = match Simulation::with_options(scenario, 1, options) {
        Ok(sim) => sim,
        Err(e) => {
            eprintln!("swarm: {e}");
            std::process::exit(1);
        }
    };
    let mut out = SimOutput::default();
    // warm-up second: buffers reach their working size
    sim.run_until(1.0, &mut out);
    let gateways = sim.gateway_count();
    let serial_len = |out: &SimOutput| {
        (0..gateways)
            .map(|k| out.gateway(k).len() as u64)
            .sum::<u64>()
    };
    let mut bytes = serial_len(&out);
    let allocs_before = ALLOCATIONS.load(Ordering::Relaxed);
    let start = Instant::now();
    let mut t = 1.0;
    while t < seconds + 1.0 {
        out.clear();
        t += 1.0;
        sim.run_until(t, &mut out);
        bytes += serial_len(&out);
    }
    let wall = start.elapsed().as_secs_f64();
    let allocs = ALLOCATIONS.load(Ordering::Relaxed) - allocs_before;

    let mut reports = 0u64;
    let mut edges = 0u64;
    let mut out_of_reach = 0u64;
    for i in 0..motes {
        if let (Some(fw), Some(rx)) = (sim.firmware_stats(i), sim.reception_stats(i)) {
            reports += fw.reports as u64;
            edges += rx.edges;
            out_of_reach += rx.slots_out_of_reach;
        }
    }
    let g = sim.gateway_stats();
    let mote_slots = motes as f64 * seconds * 120.0;
    println!(
        "swarm: {motes} motes x {seconds} s simulated in {wall:.2} s wall on {threads} threads \
         ({gateways} channel(s) and OpenMote(s), {batch} reports per frame)"
    );
    println!(
        "  ratio: {:.1}x faster than real time (target: 60 s in < 10 s, i.e. > 6x)",
        seconds / wall
    );
    println!(
        "  {:.0} mote-slots/s, {:.0} firmware edges/s, {} reports made by the firmware, {} slots out of reach",
        mote_slots / wall,
        edges as f64 / wall,
        reports,
        out_of_reach
    );
    println!(
        "  radio: {} frames sent, {} delivered, {} collided, {} lost, {} gave up (CSMA); {} serial bytes",
        g.frames_transmitted,
        g.frames_delivered,
        g.frames_collided,
        g.frames_lost,
        g.channel_access_failures,
        bytes
    );
    println!(
        "  allocations during the timed run: {allocs} ({:.4} per 1,000 mote-slots; per-pass buffers and threads only)",
        allocs as f64 / mote_slots * 1000.0
    );
}
