//! Lighthouse camera model, DLT triangulation from N lighthouses, and PnP calibration.
#![deny(missing_docs)]
