//! The rig every serial test starts from: a simulated gateway on a pty, a listening Zenoh
//! session with a pose subscriber, the poses file of the simulation's stations, the daemon's
//! setup; feeding the simulation into the pty and waiting for poses.

use std::collections::BTreeMap;
use std::time::Duration;

use lighthouse_sim::Simulation;

use super::{daemon, daemon::Setup, pty::PtyGateway, schema::PoseSchema, zenoh};

/// A pty gateway, a listening test session with a pose subscriber, and the poses file of
/// `sim`'s stations: what every serial test starts from.
pub struct Rig {
    /// The simulated gateway.
    pub pty: PtyGateway,
    /// The test's Zenoh session (the daemon connects to it).
    pub session: ::zenoh::Session,
    /// Subscriber on `lighthouse/mote/*/pose`.
    pub subscriber: super::PoseSubscriber,
    /// The daemon's configuration.
    pub setup: Setup,
    /// The pose schema.
    pub schema: PoseSchema,
}

impl Rig {
    /// Builds the rig for `sim`, named `name`.
    pub async fn new(name: &str, sim: &Simulation) -> Rig {
        let pty = PtyGateway::new(name).expect("pty");
        let poses = pty.dir().join("poses.json");
        daemon::write_poses(&poses, sim.station_poses());
        let port = zenoh::free_port();
        let session = zenoh::listening_session(port).await;
        let subscriber = zenoh::pose_subscriber(&session).await;
        let setup = Setup::serial(pty.path(), &poses, port);
        Rig {
            pty,
            session,
            subscriber,
            setup,
            schema: PoseSchema::load(),
        }
    }

    /// Starts the daemon in this process.
    pub async fn start(&self) -> lighthoused::Daemon {
        daemon::start(self.setup.config()).await
    }

    /// Writes `seconds` of simulation into the pty, `mutate` may alter each chunk's bytes.
    /// Returns the largest laser tick of the truth per mote (the stream's position, on the
    /// scale of the poses' `mote_ticks`).
    pub async fn feed(
        &mut self,
        sim: &mut Simulation,
        seconds: f64,
        mut mutate: impl FnMut(&mut Vec<u8>),
    ) -> BTreeMap<String, u32> {
        let mut last = BTreeMap::new();
        let end = sim.sim_time_s() + seconds;
        while sim.sim_time_s() < end - 1e-9 {
            let mut chunk = sim.next_chunk(0.05);
            for t in &chunk.truth {
                last.insert(format!("{:016x}", t.address), t.laser_tick);
            }
            mutate(&mut chunk.gateway_bytes);
            self.pty.write_bounded(&chunk.gateway_bytes).await;
        }
        last
    }

    /// Waits until every mote in `after` has at least `n` poses whose measurement is later than
    /// the tick given for it (any pose for `None`); returns those poses.
    pub async fn poses_after(
        &self,
        after: &BTreeMap<String, Option<u32>>,
        n: usize,
        within: Duration,
    ) -> Vec<super::Pose> {
        let later = |p: &super::Pose| {
            let tick = p.json["time"]["mote_ticks"].as_u64().unwrap_or(0) as u32;
            match after.get(&p.mote) {
                Some(Some(b)) => (tick.wrapping_sub(*b) as i32) > 0,
                Some(None) => true,
                None => false,
            }
        };
        let poses = super::collect_poses(&self.subscriber, &self.schema, within, |poses| {
            after
                .keys()
                .all(|m| poses.iter().filter(|p| &p.mote == m && later(p)).count() >= n)
        })
        .await;
        poses.into_iter().filter(|p| later(p)).collect()
    }

    /// Feeds the simulation 0.1 s at a time, collecting poses in between, until every mote in
    /// `after` has `n` poses later than its tick (see [`Rig::poses_after`]) or `within` passed.
    /// Feeding while waiting keeps the test robust to samples that Zenoh drops by design
    /// (`CongestionControl::Drop`) when a loaded machine lags. Returns the later poses and the
    /// stream's position per mote.
    pub async fn feed_until(
        &mut self,
        sim: &mut Simulation,
        after: &BTreeMap<String, Option<u32>>,
        n: usize,
        within: Duration,
    ) -> (Vec<super::Pose>, BTreeMap<String, u32>) {
        let deadline = tokio::time::Instant::now() + within;
        let mut poses: Vec<super::Pose> = Vec::new();
        let mut position = BTreeMap::new();
        loop {
            let enough = after
                .keys()
                .all(|m| poses.iter().filter(|p| &p.mote == m).count() >= n);
            if enough || tokio::time::Instant::now() >= deadline {
                return (poses, position);
            }
            position.extend(self.feed(sim, 0.1, |_| {}).await);
            poses.extend(
                self.poses_after(after, usize::MAX, Duration::from_millis(50))
                    .await,
            );
        }
    }
}
