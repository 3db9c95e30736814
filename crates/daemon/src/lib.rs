//! lighthoused: reads OpenMote gateway bytes (serial, simulator or replay), tracks every mote and publishes poses on Zenoh.
#![deny(missing_docs)]
