//! The estimator on the real take 5 log (`shared/data/take5/angles.csv`): its `mote_ticks`
//! come from the SCuM's crystal-free RF timer.
use super::*;

/// Valid rows of the take 5 log as (stream 0..4, angle deg, ticks).
fn rows() -> Option<Vec<(usize, f64, u32)>> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/take5/angles.csv"
    );
    let text = std::fs::read_to_string(path).ok()?;
    let mut out = Vec::new();
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .filter_map(|f| f.trim().parse().ok())
            .collect();
        if v.len() != 5 {
            continue;
        }
        if let Some(stream) = (0..4).find(|&i| v[i] > 0.0 && v[i] < 180.0)
            && v[4] >= 0.0
            && v[4] < 4_294_967_296.0
        {
            out.push((stream, v[stream], v[4] as u32));
        }
    }
    Some(out)
}

/// Runs the estimator over the log; returns (rate, std ppm, stats, rate after 10 s).
fn run(
    rows: &[(usize, f64, u32)],
    stream_of: impl Fn(usize) -> usize,
    sync_of: impl Fn(f64, u32) -> u32,
) -> (f64, f64, ClockStats, f64) {
    let mut clock = ClockEstimator::with_config(
        10e6,
        // The log's times are noisier than bare sync times: ~5 us RMS with a heavy tail,
        // and each stream's offset wanders with the angle (the residual sweep term).
        ClockConfig {
            event_jitter_s: 10e-6,
            phase_walk_s_per_sqrt_s: 30e-6,
            ..ClockConfig::default()
        },
    );
    let t0 = rows[0].2;
    let mut at_10_s = None;
    let mut trace: Vec<(f64, f64, f64)> = Vec::new();
    for &(stream, angle, ticks) in rows {
        clock.observe_stream(stream_of(stream), sync_of(angle, ticks));
        let elapsed = f64::from(ticks.wrapping_sub(t0)) / 10.82e6;
        if at_10_s.is_none() && elapsed > 10.0 {
            at_10_s = Some(clock.rate_hz());
        }
        if ((elapsed * 30.0) as u64).is_multiple_of(300) {
            trace.push((elapsed, clock.rate_hz(), clock.std_ppm()));
        }
    }
    trace.dedup_by(|a, b| (a.0 - b.0).abs() < 1.0);
    for (t, rate, std) in trace {
        eprintln!("  {t:6.1} s: {rate:.0} Hz +- {std:.1} ppm");
    }
    (
        clock.rate_hz(),
        clock.std_ppm(),
        clock.stats(),
        at_10_s.unwrap_or(f64::NAN),
    )
}

#[test]
fn take5_rate() {
    let Some(rows) = rows() else {
        eprintln!("take5_rate: shared/data/take5/angles.csv not found, skipped");
        return;
    };
    // The log's ticks are not the bare sync time: per stream they move with the angle by
    // ~0.47 x the sweep time (see docs/accuracy.md). Per-stream offsets absorb the fixed
    // part; subtracting half the sweep time removes most of the moving part.
    let half_sweep = |angle_deg: f64, ticks: u32| {
        ticks.wrapping_sub((0.5 * angle_deg / 21600.0 * 10.825e6).round() as u32)
    };
    for (name, by_stream, corrected) in [
        ("per lighthouse, raw ticks", false, false),
        ("per stream, raw ticks", true, false),
        ("per stream, ticks - sweep/2", true, true),
        ("per lighthouse, ticks - sweep/2", false, true),
    ] {
        let (rate, std, stats, at_10) = run(
            &rows,
            |s| if by_stream { s } else { s / 2 },
            |a, t| if corrected { half_sweep(a, t) } else { t },
        );
        eprintln!(
            "take5 {name}: rate {rate:.1} Hz +- {std:.2} ppm (after 10 s: {at_10:.1} Hz), {stats:?}"
        );
        if corrected && by_stream {
            // 10.8254 MHz at the end, drifting down from 10.830 MHz over the first minute.
            assert!((rate - 10.8254e6).abs() < 10.8254 * 100.0, "{name}: {rate}");
            assert!((at_10 - rate).abs() < 10.8254 * 1000.0, "{name}: {at_10}");
            assert!(std < 20.0, "{name}: {std}");
            assert!(
                stats.accepted as usize > rows.len() * 95 / 100,
                "{name}: {stats:?}"
            );
        }
    }
}
