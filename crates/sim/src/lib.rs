//! Physical simulator: lighthouse v1 base stations, motes running the real firmware, a virtual OpenMote gateway.
#![deny(missing_docs)]
