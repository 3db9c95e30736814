//! Fuzz the forwarded-frames batch parser (`lighthouse_proto::forward`): never panics, a checked
//! batch yields exactly `count` records, and re-emitting them gives the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lighthouse_proto::forward::{Batch, BatchRepr, HEADER_LEN};

fuzz_target!(|data: &[u8]| {
    let Ok(batch) = Batch::new_checked(data) else {
        return;
    };
    let repr = BatchRepr::parse(&batch).expect("checked");
    let mut out = vec![0u8; data.len()];
    let mut header = [0u8; HEADER_LEN];
    repr.emit(&mut header);
    out[..HEADER_LEN].copy_from_slice(&header);
    let mut at = HEADER_LEN;
    let mut n = 0;
    for frame in batch.frames() {
        at += frame.emit(&mut out[at..]).expect("fits");
        n += 1;
    }
    assert_eq!(n, usize::from(repr.count));
    assert_eq!(at, data.len());
    // the reserved bytes are ignored on parse and zero on emit
    assert_eq!(out[..14], data[..14]);
    assert_eq!(out[HEADER_LEN..], data[HEADER_LEN..]);
});
