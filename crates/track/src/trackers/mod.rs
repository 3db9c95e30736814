//! The selectable trackers ([`TrackerKind`]: `ekf`, `fresh-dlt`, `latest`, `ekf-smooth`) and
//! the [`TrackerFactory`] that builds them for many motes.

mod dlt;
mod ekf;
mod poses;
mod smoother;

pub use dlt::{FreshDltTracker, LatestTracker};
pub use ekf::{
    AGILE_ACCEL_PSD_M2_S3, EkfState, EkfStats, EkfTracker, ProcessModel, STEADY_ACCEL_PSD_M2_S3,
};
pub use poses::Poses;
pub use smoother::SmoothedEkfTracker;

use crate::{TrackError, Tracker, TrackerConfig};
use core::fmt;
use core::str::FromStr;
use serde::{Deserialize, Serialize};

/// The selectable trackers. In config files and on the command line each is its kebab-case
/// name (`ekf`, `fresh-dlt`, `latest`, `ekf-smooth`): serde, [`FromStr`] (so clap can parse it
/// with `value_parser`) and [`Display`](fmt::Display) all use [`TrackerKind::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrackerKind {
    /// [`EkfTracker`]: the EKF on single angles (the best live tracker, the default).
    #[default]
    Ekf,
    /// [`FreshDltTracker`]: a DLT fix from the angles no older than the age limit.
    FreshDlt,
    /// [`LatestTracker`]: the paper's method, a DLT fix from the latest angle of each stream.
    Latest,
    /// [`SmoothedEkfTracker`]: the EKF with a fixed-lag smoother; publishes each fix
    /// [`crate::EkfConfig::smoother_lag`] measurements late (eval, recordings).
    EkfSmooth,
}

impl TrackerKind {
    /// Every kind, the default (best live tracker) first.
    pub const ALL: [TrackerKind; 4] = [
        TrackerKind::Ekf,
        TrackerKind::FreshDlt,
        TrackerKind::Latest,
        TrackerKind::EkfSmooth,
    ];

    /// The kind's stable name, as in config files, `--tracker` and [`Tracker::name`].
    pub const fn name(self) -> &'static str {
        match self {
            TrackerKind::Ekf => "ekf",
            TrackerKind::FreshDlt => "fresh-dlt",
            TrackerKind::Latest => "latest",
            TrackerKind::EkfSmooth => "ekf-smooth",
        }
    }

    /// Builds a tracker of this kind for one mote.
    ///
    /// `poses` (2 to [`MAX_LIGHTHOUSES`](crate::MAX_LIGHTHOUSES) of them) may be a `Vec`, a slice or an already shared
    /// [`Poses`] (cheap to clone for many motes). The config is validated first.
    pub fn build(
        self,
        poses: impl Into<Poses>,
        config: &TrackerConfig,
    ) -> Result<Box<dyn Tracker>, TrackError> {
        let poses = poses.into();
        Ok(match self {
            TrackerKind::Latest => Box::new(LatestTracker::new(poses, config)?),
            TrackerKind::FreshDlt => Box::new(FreshDltTracker::new(poses, config)?),
            TrackerKind::Ekf => Box::new(EkfTracker::new(poses, config)?),
            TrackerKind::EkfSmooth => Box::new(SmoothedEkfTracker::new(poses, config)?),
        })
    }
}

impl fmt::Display for TrackerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TrackerKind {
    type Err = TrackError;

    /// The kind called `name` ([`TrackerKind::name`]); [`TrackError::UnknownTracker`] else.
    fn from_str(name: &str) -> Result<TrackerKind, TrackError> {
        TrackerKind::ALL
            .into_iter()
            .find(|kind| kind.name() == name)
            .ok_or_else(|| TrackError::UnknownTracker {
                name: name.to_owned(),
            })
    }
}

/// Builds the tracker called `name` for one mote: `name.parse::<TrackerKind>()` then
/// [`TrackerKind::build`]. A thin wrapper for the callers that still hold the name as a string.
pub fn tracker_by_name(
    name: &str,
    poses: impl Into<Poses>,
    config: &TrackerConfig,
) -> Result<Box<dyn Tracker>, TrackError> {
    name.parse::<TrackerKind>()?.build(poses, config)
}

/// Builds trackers of one kind for many motes (the daemon's mote table): the configuration is
/// checked and converted once, and every tracker built shares it (an `Arc`) instead of holding
/// its own copy.
#[derive(Debug, Clone)]
pub struct TrackerFactory {
    template: Template,
}

/// A fresh tracker of each kind, cloned for every new mote (the clone shares the parameters).
#[derive(Debug, Clone)]
enum Template {
    Latest(LatestTracker),
    FreshDlt(FreshDltTracker),
    Ekf(Box<EkfTracker>),
    EkfSmooth(Box<SmoothedEkfTracker>),
}

impl TrackerFactory {
    /// A factory of the tracker called `name`: `name.parse::<TrackerKind>()` then
    /// [`TrackerFactory::for_kind`]. A thin wrapper for the callers that still hold the name as
    /// a string.
    pub fn new(
        name: &str,
        poses: impl Into<Poses>,
        config: &TrackerConfig,
    ) -> Result<TrackerFactory, TrackError> {
        TrackerFactory::for_kind(name.parse()?, poses, config)
    }

    /// A factory of trackers of `kind`; the same checks and errors as [`TrackerKind::build`].
    pub fn for_kind(
        kind: TrackerKind,
        poses: impl Into<Poses>,
        config: &TrackerConfig,
    ) -> Result<TrackerFactory, TrackError> {
        let poses = poses.into();
        let template = match kind {
            TrackerKind::Latest => Template::Latest(LatestTracker::with_params(
                dlt::DltParams::new(poses, config)?,
            )),
            TrackerKind::FreshDlt => Template::FreshDlt(FreshDltTracker::with_params(
                dlt::DltParams::new(poses, config)?,
            )),
            TrackerKind::Ekf => Template::Ekf(Box::new(EkfTracker::with_params(
                ekf::EkfParams::new(poses, config)?,
            ))),
            TrackerKind::EkfSmooth => {
                Template::EkfSmooth(Box::new(SmoothedEkfTracker::new(poses, config)?))
            }
        };
        Ok(TrackerFactory { template })
    }

    /// The kind of tracker built.
    pub fn kind(&self) -> TrackerKind {
        match &self.template {
            Template::Latest(_) => TrackerKind::Latest,
            Template::FreshDlt(_) => TrackerKind::FreshDlt,
            Template::Ekf(_) => TrackerKind::Ekf,
            Template::EkfSmooth(_) => TrackerKind::EkfSmooth,
        }
    }

    /// The tracker's name ([`TrackerKind::name`] of [`TrackerFactory::kind`]).
    pub fn name(&self) -> &'static str {
        self.kind().name()
    }

    /// Sets (`None`: clears) the factory calibration of lighthouse `lighthouse` for every
    /// tracker built from now on ([`Tracker::set_factory_calibration`]; they share it). Trackers
    /// already built are not changed.
    pub fn set_factory_calibration(
        &mut self,
        lighthouse: usize,
        calibration: Option<lighthouse_geometry::FactoryCalibration>,
    ) {
        match &mut self.template {
            Template::Latest(t) => t.set_factory_calibration(lighthouse, calibration),
            Template::FreshDlt(t) => t.set_factory_calibration(lighthouse, calibration),
            Template::Ekf(t) => t.set_factory_calibration(lighthouse, calibration),
            Template::EkfSmooth(t) => t.set_factory_calibration(lighthouse, calibration),
        }
    }

    /// A new tracker (no state yet) sharing the factory's parameters.
    pub fn build(&self) -> Box<dyn Tracker> {
        match &self.template {
            Template::Latest(t) => Box::new(t.clone()),
            Template::FreshDlt(t) => Box::new(t.clone()),
            Template::Ekf(t) => Box::new((**t).clone()),
            Template::EkfSmooth(t) => Box::new((**t).clone()),
        }
    }
}

#[cfg(test)]
pub(crate) mod scene;
#[cfg(test)]
pub(crate) mod take5;

#[cfg(test)]
mod factory_tests {
    use super::scene::{self, Noise};
    use super::*;

    #[test]
    fn tracker_kinds_are_their_names_everywhere() {
        let names: Vec<_> = TrackerKind::ALL.iter().map(|k| k.name()).collect();
        assert_eq!(names, ["ekf", "fresh-dlt", "latest", "ekf-smooth"]);
        assert_eq!(TrackerKind::default(), TrackerKind::ALL[0]);
        let poses = scene::take5_poses();
        for kind in TrackerKind::ALL {
            assert_eq!(kind.to_string(), kind.name());
            assert_eq!(kind.name().parse::<TrackerKind>(), Ok(kind));
            let json = serde_json::to_string(&kind).unwrap();
            assert_eq!(json, format!("\"{}\"", kind.name()));
            assert_eq!(serde_json::from_str::<TrackerKind>(&json).unwrap(), kind);
            let tracker = kind
                .build(poses.clone(), &TrackerConfig::default())
                .unwrap();
            assert_eq!(tracker.name(), kind.name());
        }
        assert_eq!(
            "nope".parse::<TrackerKind>(),
            Err(TrackError::UnknownTracker {
                name: "nope".into()
            })
        );
        assert!(serde_json::from_str::<TrackerKind>("\"Ekf\"").is_err());
        assert!(matches!(
            tracker_by_name("nope", poses, &TrackerConfig::default()),
            Err(TrackError::UnknownTracker { .. })
        ));
    }

    #[test]
    fn factory_trackers_share_the_config_and_match_tracker_by_name() {
        let poses = scene::take5_poses();
        let noise = Noise {
            sigma_rad: 0.002,
            outlier_fraction: 0.05,
            drop_fraction: 0.0,
        };
        let samples = scene::stream(&poses, |_| scene::centre(), 0.0, 400, noise, 7);
        let config = TrackerConfig::default();
        for kind in TrackerKind::ALL {
            let name = kind.name();
            let factory = TrackerFactory::new(name, poses.clone(), &config).unwrap();
            assert_eq!(factory.name(), name);
            assert_eq!(factory.kind(), kind);
            let mut a = factory.build();
            let mut b = factory.build();
            let mut reference = tracker_by_name(name, poses.clone(), &config).unwrap();
            assert_eq!(reference.name(), name);
            let mut fixes = 0;
            for s in &samples {
                let want = reference.update(&s.measurement);
                assert_eq!(a.update(&s.measurement), want, "{name}");
                fixes += want.is_some() as usize;
            }
            assert!(fixes > 100, "{name}: {fixes} fixes");
            // A second tracker of the factory starts fresh (the first one's state is its own).
            assert_eq!(b.update(&samples[0].measurement), None, "{name}");
        }
        // The EKF's state is small (issue 14: at most 1 KiB per mote with two motion models
        // and the adapted noise): the config is shared, not copied into every tracker.
        eprintln!("EkfTracker: {} B", std::mem::size_of::<EkfTracker>());
        assert!(
            std::mem::size_of::<EkfTracker>() <= 1024,
            "{}",
            std::mem::size_of::<EkfTracker>()
        );
        // A DLT tracker: 16 B per stream, the shared parameters' pointer, and the velocity
        // its covariance takes from its fixes (an anchor fix and the velocity, 48 B at most).
        eprintln!(
            "FreshDltTracker: {} B",
            std::mem::size_of::<FreshDltTracker>()
        );
        assert!(std::mem::size_of::<FreshDltTracker>() <= 16 * 8 + 8 + 48);
        assert!(matches!(
            TrackerFactory::new("nope", poses.clone(), &config),
            Err(TrackError::UnknownTracker { .. })
        ));
    }
}

#[cfg(test)]
mod no_alloc {
    //! The daemon keeps thousands of trackers: an update must not touch the heap. A counting
    //! global allocator (per thread, so parallel tests do not interfere) checks it.
    use super::scene::{self, Noise};
    use super::*;
    use crate::clock::ClockEstimator;
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    struct Counting;

    thread_local! {
        static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    }

    // SAFETY: forwards to the system allocator unchanged; only counts.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
            // SAFETY: same contract as the caller's.
            unsafe { System.alloc(layout) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            // SAFETY: same contract as the caller's.
            unsafe { System.dealloc(ptr, layout) }
        }
    }

    #[global_allocator]
    static GLOBAL: Counting = Counting;

    fn allocations() -> u64 {
        ALLOCATIONS.with(Cell::get)
    }

    #[test]
    fn updates_do_not_allocate() {
        let poses = scene::take5_poses();
        let noise = Noise {
            sigma_rad: 0.002,
            outlier_fraction: 0.05,
            drop_fraction: 0.05,
        };
        let samples = scene::stream(&poses, |_| scene::centre(), 0.0, 2000, noise, 61);
        let config = TrackerConfig::default();
        let mut trackers: Vec<Box<dyn Tracker>> = ["latest", "fresh-dlt", "ekf"]
            .iter()
            .map(|name| tracker_by_name(name, poses.clone(), &config).unwrap())
            .collect();
        let mut clock = ClockEstimator::new(10e6);
        let before = allocations();
        let mut fixes = 0;
        for (i, s) in samples.iter().enumerate() {
            for tracker in trackers.iter_mut() {
                fixes += tracker.update(&s.measurement).is_some() as usize;
            }
            clock.observe_sync(
                s.measurement.lighthouse,
                (s.measurement.time_s * 10.82e6) as u32,
            );
            if i == 1000 {
                trackers[2].reset();
            }
        }
        assert_eq!(allocations() - before, 0, "heap allocations during updates");
        assert!(fixes > 3000);
        // The counter does count.
        let boxed = std::hint::black_box(Box::new(5u64));
        assert!(allocations() > before && *boxed == 5);
    }
}
