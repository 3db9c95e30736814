//! The library of the `lighthouse` operator CLI: one module per subcommand (its clap `Args` and
//! its `run`), so the binary is a thin dispatcher and tests call the same code.
#![deny(missing_docs)]

pub mod calibrate;
pub mod connect;
pub mod decode;
pub mod eval;
pub mod frame;
pub mod noise;
pub mod replay;
pub mod sim;
pub mod status;
pub mod sub;
pub mod view;
