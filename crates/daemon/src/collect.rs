//! The engine's sink: what the pipeline produced under its lock, encoded into one arena and
//! put on Zenoh after the lock is released (so a slow put never holds up a query).
use std::ops::Range;
use std::sync::atomic::Ordering;

use tracing::{debug, info, warn};

use crate::MoteId;
use crate::events::{AnglesEvent, PoseEvent};
use crate::pipeline::Sink;
use crate::publish::Outlets;
use crate::sample::{MoteStatusSample, StationInfoSample};
use crate::state::State;
use crate::table::Removal;

/// What the pipeline produced, published after the pipeline lock is released.
pub(crate) struct Collected {
    arena: Vec<u8>,
    items: Vec<(MoteId, Item)>,
    /// Whether measurements are encoded and published (`zenoh.publish_angles`).
    angles: bool,
    /// `[ros2]`'s frame id: each pose is also encoded as a ROS 2 message.
    ros2_frame: Option<String>,
}

enum Item {
    Pose(Range<usize>),
    Ros2Pose(Range<usize>),
    Angles(Range<usize>),
    StationInfo(u8, Range<usize>),
    Status(Range<usize>),
    Added,
    Removed(Removal),
}

impl Collected {
    /// An empty sink; `angles` = whether to publish every measurement.
    pub(crate) fn new(angles: bool) -> Collected {
        Collected {
            arena: Vec::new(),
            items: Vec::new(),
            angles,
            ros2_frame: None,
        }
    }

    /// Also encodes every pose as a ROS 2 message with `frame_id` (when `Some`).
    pub(crate) fn ros2(mut self, frame_id: Option<&str>) -> Collected {
        self.ros2_frame = frame_id.map(str::to_string);
        self
    }

    /// Encodes with `write` into the arena and records the item.
    fn push(
        &mut self,
        mote: MoteId,
        write: impl FnOnce(&mut Vec<u8>),
        item: impl FnOnce(Range<usize>) -> Item,
    ) {
        let start = self.arena.len();
        write(&mut self.arena);
        self.items.push((mote, item(start..self.arena.len())));
    }
}

impl Sink for Collected {
    fn pose(&mut self, pose: &PoseEvent<'_>) {
        self.push(pose.mote, |out| crate::encode::pose(out, pose), Item::Pose);
        if let Some(frame) = self.ros2_frame.take() {
            let message = crate::encode::ros2_message(pose, &frame);
            self.push(
                pose.mote,
                |out| crate::ros2::encode_pose(out, &message),
                Item::Ros2Pose,
            );
            self.ros2_frame = Some(frame);
        }
    }
    fn angles(&mut self, angles: &AnglesEvent<'_>) {
        if self.angles {
            self.push(
                angles.mote,
                |out| crate::encode::angles(out, angles),
                Item::Angles,
            );
        }
    }
    fn mote_added(&mut self, mote: MoteId) {
        self.items.push((mote, Item::Added));
    }
    fn station_info(&mut self, info: &StationInfoSample) {
        let lighthouse = info.lighthouse;
        self.push(
            info.mote,
            |out| {
                let _ = serde_json::to_writer(out, info);
            },
            |r| Item::StationInfo(lighthouse, r),
        );
    }
    fn mote_removed(&mut self, mote: MoteId, why: Removal) {
        self.items.push((mote, Item::Removed(why)));
    }
    fn mote_status(&mut self, status: &MoteStatusSample) {
        self.push(
            status.mote,
            |out| {
                let _ = serde_json::to_writer(out, status);
            },
            Item::Status,
        );
    }
}

impl Collected {
    /// Puts what was collected when the Zenoh session is open; drops it (counted in `shared`
    /// as `unconnected_dropped`) while it is not (client mode waiting for its router: the
    /// motes added meanwhile get their tokens when it opens).
    pub(crate) fn publish_or_drop(
        &mut self,
        connection: &crate::connection::Connection,
        shared: &State,
    ) {
        match connection.outlets() {
            Some(outlets) => self.publish(&outlets, shared),
            None => {
                let samples = self
                    .items
                    .iter()
                    .filter(|(_, item)| !matches!(item, Item::Added | Item::Removed(_)))
                    .count();
                self.items.clear();
                self.arena.clear();
                shared.count_unconnected_dropped(samples as u64);
            }
        }
    }

    /// Puts every item on Zenoh (in order) and counts the puts in `shared`.
    pub(crate) fn publish(&mut self, outlets: &Outlets, shared: &State) {
        let (mut ok, mut failed) = (0u64, 0u64);
        for (mote, item) in self.items.drain(..) {
            let put = match item {
                Item::Pose(r) => outlets.pose(mote, &self.arena[r]),
                Item::Ros2Pose(r) => {
                    outlets.ros2_pose(mote, &self.arena[r]);
                    continue;
                }
                Item::Angles(r) => outlets.angles(mote, &self.arena[r]),
                Item::Status(r) => outlets.mote_status(mote, &self.arena[r]),
                Item::StationInfo(lighthouse, r) => {
                    outlets.station_info(lighthouse, &self.arena[r])
                }
                Item::Added => {
                    info!(mote = %mote, "new mote");
                    if let Err(err) = outlets.add_mote(mote) {
                        warn!(mote = %mote, cause = %err, "cannot declare the mote's liveliness token");
                    }
                    continue;
                }
                Item::Removed(why) => {
                    if why == Removal::Evicted {
                        debug!(mote = %mote, "mote evicted: table full (motes.max_motes)");
                    }
                    outlets.remove_mote(mote);
                    continue;
                }
            };
            if put {
                ok += 1;
            } else {
                failed += 1;
            }
        }
        self.arena.clear();
        shared.count_published(ok, failed);
        shared.set_tokens(
            outlets.token_count() as u64,
            outlets.tokens_refused.load(Ordering::Relaxed),
        );
        shared.set_ros2(outlets.ros2_stats());
    }
}
