//! The SCuM mote program: photodiode edge timestamps in, framed 802.15.4 lighthouse reports out.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![deny(missing_docs)]
