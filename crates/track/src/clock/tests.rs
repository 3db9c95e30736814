//! Tests of the clock estimator on synthetic sync sequences: convergence, drift, gaps, outliers.

use super::*;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// A synthetic sync sequence: lighthouse A sweeps slots 0, 1 (mod 4), B slots 2, 3 with its
/// sync 417 us later; the mote's clock has `rate(t)` Hz; reports are missed at `miss`,
/// replaced by a random tick value at `outlier`, timed with `jitter_s` noise.
struct Synth {
    start_ticks: u32,
    miss: f64,
    outlier: f64,
    jitter_s: f64,
}

fn synth(
    s: &Synth,
    rate: impl Fn(f64) -> f64,
    duration_s: f64,
    seed: u64,
) -> Vec<(f64, usize, u32)> {
    let mut rng = SmallRng::seed_from_u64(seed);
    let jitter = Normal::new(0.0, s.jitter_s).unwrap();
    let mut out = Vec::new();
    // Integrate the rate: ticks(t) = start + int rate dt, 1 ms steps.
    let mut ticks = f64::from(s.start_ticks);
    let mut t = 0.0;
    let step = 1e-4;
    let mut slot = 0u64;
    while t < duration_s {
        let lighthouse = ((slot % 4) / 2) as usize;
        let event_t = slot as f64 * SLOT_S + if lighthouse == 1 { 417e-6 } else { 0.0 };
        while t + step <= event_t {
            ticks += rate(t + 0.5 * step) * step;
            t += step;
        }
        let event_ticks = ticks + rate(t) * (event_t - t + jitter.sample(&mut rng));
        slot += 1;
        if rng.random::<f64>() < s.miss {
            continue;
        }
        let raw = if rng.random::<f64>() < s.outlier {
            rng.random::<u32>()
        } else {
            (event_ticks.round() as u64 % (1u64 << 32)) as u32
        };
        out.push((event_t, lighthouse, raw));
    }
    out
}

const TRUE_HZ: f64 = 10.82e6;

#[test]
fn is_small() {
    // The daemon keeps one per mote (issue 5: <= 1 KiB per tracked mote in all).
    let size = std::mem::size_of::<ClockEstimator>();
    assert!(size <= 208, "{size} B");
    // A custom noise model is kept (boxed), the default one is not copied.
    let custom = ClockConfig {
        gate_sigma: 4.0,
        ..ClockConfig::default()
    };
    assert_eq!(ClockEstimator::with_config(10e6, custom).config(), &custom);
    assert_eq!(ClockEstimator::new(10e6).config(), &ClockConfig::default());
    assert_eq!(Offsets::NONE.get(3), None);
    let mut o = Offsets::NONE;
    o.set(3, 4512.25);
    o.set(MAX_CLOCK_STREAMS, 1.0);
    assert_eq!(o.get(3), Some(4512.25));
    assert_eq!(o.get(MAX_CLOCK_STREAMS), None);
}

#[test]
fn converges_from_nominal_within_20_ppm_in_10_s_with_drift() {
    // 10.82 MHz drifting +3 ppm/s, 20% missed reports, 1% garbage, 2 us jitter, and a
    // tick counter that wraps during the run.
    let rate = |t: f64| TRUE_HZ * (1.0 + 3e-6 * t);
    let s = Synth {
        start_ticks: u32::MAX - 30_000_000,
        miss: 0.2,
        outlier: 0.01,
        jitter_s: 2e-6,
    };
    let events = synth(&s, rate, 20.0, 1);
    let mut clock = ClockEstimator::new(10e6);
    let mut checked = 0;
    for (t, lighthouse, raw) in events {
        clock.observe_sync(lighthouse, raw);
        if t >= 10.0 {
            let error_ppm = (clock.rate_hz() / rate(t) - 1.0) * 1e6;
            assert!(error_ppm.abs() < 20.0, "t {t}: error {error_ppm} ppm");
            assert!(
                error_ppm.abs() < 5.0 * clock.std_ppm().max(1.0),
                "{error_ppm} vs {}",
                clock.std_ppm()
            );
            checked += 1;
        }
    }
    assert!(checked > 900, "{checked}");
    assert!(clock.stats().rejected > 0);
    assert!(clock.std_ppm() < 20.0);
}

#[test]
fn follows_a_temperature_cycle() {
    // The simulator's drift model (lighthouse-sim `MoteClock`): 40 ppm amplitude over a
    // 240 s cycle, here at its steepest (1.05 ppm/s), 60 s, 10% missed reports.
    let rate = |t: f64| TRUE_HZ * (1.0 + 40e-6 * (core::f64::consts::TAU * t / 240.0).sin());
    let s = Synth {
        start_ticks: 7,
        miss: 0.1,
        outlier: 0.005,
        jitter_s: 2e-6,
    };
    let events = synth(&s, rate, 60.0, 4);
    let mut clock = ClockEstimator::new(10e6);
    let mut worst: f64 = 0.0;
    for (t, lighthouse, raw) in events {
        clock.observe_sync(lighthouse, raw);
        if t >= 10.0 {
            worst = worst.max((clock.rate_hz() / rate(t) - 1.0).abs() * 1e6);
        }
    }
    eprintln!("temperature cycle: worst error after 10 s {worst:.2} ppm");
    assert!(worst < 20.0, "{worst} ppm");
}

#[test]
fn converges_within_seconds() {
    let s = Synth {
        start_ticks: 12_345,
        miss: 0.3,
        outlier: 0.0,
        jitter_s: 3e-6,
    };
    let events = synth(&s, |_| TRUE_HZ, 3.0, 2);
    let mut clock = ClockEstimator::new(10e6);
    for (_, lighthouse, raw) in events {
        clock.observe_sync(lighthouse, raw);
    }
    let error_ppm = (clock.rate_hz() / TRUE_HZ - 1.0) * 1e6;
    assert!(error_ppm.abs() < 20.0, "after 3 s: {error_ppm} ppm");
}

#[test]
fn survives_a_long_gap_and_keeps_time_monotonic() {
    let s = Synth {
        start_ticks: 0,
        miss: 0.1,
        outlier: 0.0,
        jitter_s: 2e-6,
    };
    let mut events = synth(&s, |_| TRUE_HZ, 12.0, 3);
    // Nothing between 4 s and 9 s (occlusion).
    events.retain(|e| e.0 < 4.0 || e.0 > 9.0);
    let mut clock = ClockEstimator::new(10e6);
    let mut last_time = f64::NEG_INFINITY;
    for (t, lighthouse, raw) in events {
        clock.observe_sync(lighthouse, raw);
        let time = clock.ticks_to_seconds(raw);
        assert!(time >= last_time - 1e-4, "time went back at {t}");
        last_time = time;
        if t > 2.0 {
            // The lighthouse time base: slots counted, so time tracks the truth.
            assert!(
                (time - t).abs() < 1e-3 + if t > 9.0 { 1e-3 } else { 0.0 },
                "{time} vs {t}"
            );
        }
    }
    assert!(((clock.rate_hz() / TRUE_HZ) - 1.0).abs() < 20e-6);
}

#[test]
fn bad_streams_and_order_are_rejected_not_fatal() {
    let mut clock = ClockEstimator::new(f64::NAN);
    assert_eq!(clock.nominal_hz(), 10e6);
    assert_eq!(
        clock.observe_stream(MAX_CLOCK_STREAMS, 5),
        ClockEvent::Rejected
    );
    assert_eq!(clock.observe_sync(0, 1_000_000), ClockEvent::Anchored);
    assert_eq!(clock.observe_sync(0, 900_000), ClockEvent::Rejected);
    assert_eq!(clock.rate_hz(), 10e6);
    assert!(!clock.is_locked(100.0));
}

#[test]
fn a_fixed_clock_is_the_callers_rate_and_eight_bytes() {
    assert_eq!(size_of::<TickClock>(), 8);
    let mut fixed = TickClock::new(ClockMode::Fixed, 10e6);
    assert_eq!(fixed.mode(), ClockMode::Fixed);
    assert_eq!(fixed.rate_hz(10.82e6), 10.82e6);
    assert_eq!(fixed.std_ppm(), None);
    assert_eq!(fixed.stats(), None);
    assert!(!fixed.is_locked(1e9));
    assert_eq!(fixed.heap_bytes(), 0);
    assert_eq!(
        fixed.observe_sync(0, 7, (1 << 32) + 7, 2.0),
        2_147_483_651.5
    );
    fixed.reset();
    assert_eq!(fixed, TickClock::Fixed);
}

#[test]
fn an_estimated_clock_is_its_estimator() {
    let mut clock = TickClock::new(ClockMode::Estimate, 10e6);
    let mut reference = ClockEstimator::new(10e6);
    assert_eq!(clock.mode(), ClockMode::Estimate);
    assert_eq!(clock.heap_bytes(), size_of::<ClockEstimator>());
    for slot in 0..600u32 {
        let lighthouse = ((slot % 4) / 2) as usize;
        let t = f64::from(slot) / 120.0 + if lighthouse == 1 { 417e-6 } else { 0.0 };
        let raw = (t * 10.82e6) as u32;
        let time_s = clock.observe_sync(lighthouse, raw, 0, 1.0);
        reference.observe_sync(lighthouse, raw);
        assert_eq!(time_s, reference.ticks_to_seconds(raw));
    }
    assert_eq!(clock.rate_hz(1.0), reference.rate_hz());
    assert_eq!(clock.std_ppm(), Some(reference.std_ppm()));
    assert_eq!(clock.stats(), Some(reference.stats()));
    assert!(clock.is_locked(20.0) && reference.is_locked(20.0));
    clock.reset();
    // Back to the nominal rate, no events (the state holds NaNs: compared by its parts).
    let fresh = ClockEstimator::new(10e6);
    assert_eq!(clock.rate_hz(1.0), fresh.rate_hz());
    assert_eq!(clock.std_ppm(), Some(fresh.std_ppm()));
    assert_eq!(clock.stats(), Some(fresh.stats()));
    assert_eq!(
        format!("{clock:?}"),
        format!("{:?}", TickClock::Estimated(Box::new(fresh)))
    );
}

#[test]
fn clock_modes_are_kebab_case() {
    assert_eq!(
        serde_json::to_string(&[ClockMode::Fixed, ClockMode::Estimate]).unwrap(),
        r#"["fixed","estimate"]"#
    );
}
