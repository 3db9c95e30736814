//! Fuzz the host's whole receive chain (`lighthouse_proto::host::Decoder`): never panics, and
//! chunking does not change the events; each good gateway frame gives one frame-level event.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lighthouse_proto::host::{Decoder, Event};
use lighthouse_proto::radio::FcsMode;

/// The events of `bytes` fed in pieces of `chunk` bytes (owned, as debug strings), and how many
/// of them were frame-level.
fn events(bytes: &[u8], chunk: usize, fcs: FcsMode) -> (Vec<String>, usize) {
    let mut decoder = Decoder::new(fcs);
    let mut out = Vec::new();
    let mut frames = 0;
    for piece in bytes.chunks(chunk) {
        decoder.push(piece, |event: Event<'_>| {
            frames += usize::from(event.is_gateway_frame());
            // the helpers must not panic either
            let _ = (event.sweep(), event.sniffed());
            out.push(format!("{event:?}"));
        });
    }
    (out, frames)
}

fuzz_target!(|data: &[u8]| {
    let Some((&first, bytes)) = data.split_first() else {
        return;
    };
    let chunk = first as usize % 64 + 1;
    let fcs = match first >> 6 {
        0 => FcsMode::Check,
        1 => FcsMode::Absent,
        _ => FcsMode::Ignore,
    };
    let (whole, frames) = events(bytes, bytes.len().max(1), fcs);
    let (chunked, chunked_frames) = events(bytes, chunk, fcs);
    assert_eq!(whole, chunked);
    assert_eq!(frames, chunked_frames);
    assert!(frames <= whole.len());
});
