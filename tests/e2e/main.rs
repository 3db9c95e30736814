//! The project's one integration-test binary: end-to-end runs of lighthoused with a real
//! pseudo-terminal, a real Zenoh session and the recorded data.

mod binary;
mod faults;
mod sim_serial;
mod support;
mod take5;
