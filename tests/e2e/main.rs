//! The project's one integration-test binary: end-to-end runs of lighthoused with a real
//! pseudo-terminal, a real Zenoh session and the recorded data.
//!
//! Run: `cargo test -p lighthoused --test e2e` (a few seconds; `-- --nocapture` prints the
//! figures). Every test uses a pty pair read by the daemon through tokio-serial, a Zenoh
//! session of its own in peer mode with multicast scouting off on a free loopback port, and
//! bounds every wait with `tokio::time::timeout`.
//! - `sim_serial`: simulated motes -> pty -> daemon -> poses valid against the JSON Schema and
//!   near the simulated truth;
//! - `take5`: the seed's take 5 replayed as legacy frames (through the pty, and through the
//!   daemon's own replay source) gives exactly the `latest` tracker's fixes (skipped when
//!   `../shared/data` is absent);
//! - `faults`: garbage and bit flips, bad reports, a closed and reopened pty, the mote cap,
//!   the Zenoh peer going away and back, the late joiner's query and liveliness, a recorded
//!   capture replayed;
//! - `binary`: the real `lighthoused` binary under SIGTERM and with bad configurations;
//! - `base_info`: the simulated stations' OOTX info blocks, decoded by the motes' firmware,
//!   published on `lighthouse/base/<index>/info` and answered to a late joiner's query;
//! - `mote_status`: the daemon's simulator (8x real time) publishes every mote's status; each
//!   mote's clock estimate converges on its true simulated rate (within 50 ppm, locked, std
//!   under 50 ppm by 15 s of mote time); the daemon status names its tracker, the gateway
//!   status counts its frames;
//! - `flood`: the binary under 100,000 spoofed addresses on one gateway beside 3 genuine motes,
//!   and 3 more on a second gateway: pose rate, latency, status, RSS, SIGTERM;
//! - `frame`: `lighthouse frame` rewrites the simulation's poses file into a chosen frame; the
//!   daemon answers `lighthouse/base/*/pose` with the file's poses, puts them on the info
//!   samples, and publishes the motes near the truth moved into that frame; `--measure`'s live
//!   part averages a still simulated mote's published poses and refuses a daemon running on
//!   another poses file;
//! - `status`: `lighthouse status` (the CLI's aggregation) against the daemon's simulator;
//! - `view`: `lighthouse view` against the daemon's simulator: its WebSocket stream read by an
//!   independent client, its HTTP routes and refusals, and the page in headless Chromium
//!   (DOM, WebGL renderer, a screenshot);
//! - `roles`: a forwarder and a tracker in two daemons give poses; a client-mode daemon
//!   without its router runs, counts what it could not put, and publishes once one is up;
//! - `netns` (issue 16; root and iproute2, else skipped unless `LIGHTHOUSE_REQUIRE_NETNS=1`):
//!   network namespaces as a router host, two gateway hosts, a tracker and a viewer host;
//!   `lighthouse-router` on `deploy/secure/router.json5` (TLS, mTLS, access control); poses
//!   through the router, duplicates of the overlapping gateways tracked once, the access
//!   control's refusals, the router late / killed and restarted, a gateway host cut off;
//! - `chip` (ignored; `tests/chip/run` runs it): the emulated SCuM binary's frames through the
//!   virtual OpenMote and a pty give poses near the truth.

mod base_info;
mod binary;
mod chip;
mod faults;
mod flood;
mod frame;
mod mote_status;
mod netns;
mod roles;
mod sim_serial;
mod status;
mod support;
mod take5;
mod view;
