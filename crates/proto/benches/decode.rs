//! Benchmarks: the gateway serial stream decoder (MB/s of gateway bytes) and the radio frame
//! decoder (frames/s). Run with `cargo bench -p lighthouse-proto`.

use divan::counter::{BytesCount, ItemsCount};
use lighthouse_proto::Axis;
use lighthouse_proto::gateway::{StreamDecoder, encode_sniffer};
use lighthouse_proto::mac;
use lighthouse_proto::radio::{FcsMode, RadioFrame, framed};
use lighthouse_proto::report::{Record, ReportRepr};

fn main() {
    divan::main();
}

/// A framed PSDU with `n` reports; sync ticks vary so some bytes need escaping.
fn psdu(seq: u8, n: usize) -> Vec<u8> {
    let records: Vec<Record> = (0..n)
        .map(|i| {
            Record::Report(ReportRepr {
                lighthouse: (i % 2) as u8,
                axis: Axis::from_bit(i % 4 >= 2),
                sync_ticks: 0x007D_1311u32
                    .wrapping_mul(seq as u32 + 1)
                    .wrapping_add(i as u32 * 83_333),
                sweep_ticks: 20_000 + 1_000 * i as u32,
                ootx_bit: Some(i % 3 == 0),
            })
        })
        .collect();
    let mut buf = [0u8; 127];
    let len = framed::emit(
        &mac::Repr::broadcast_data(0xABCD, 0x0123_4567_89AB_CDEF, seq),
        &records,
        &mut buf,
    )
    .expect("fits");
    buf[..len].to_vec()
}

/// About 1 MiB of gateway bytes: 'P' frames with 1..=9 reports each.
fn gateway_stream() -> Vec<u8> {
    let mut out = Vec::new();
    let mut seq = 0u8;
    while out.len() < 1 << 20 {
        let p = psdu(seq, 1 + seq as usize % 9);
        let mut frame = [0u8; 300];
        let n = encode_sniffer(0x0001, &p, 20, &mut frame).expect("fits");
        out.extend_from_slice(&frame[..n]);
        seq = seq.wrapping_add(1);
    }
    out
}

#[divan::bench]
fn serial_stream_decoder(bencher: divan::Bencher) {
    let stream = gateway_stream();
    bencher
        .counter(BytesCount::new(stream.len()))
        .bench_local(|| {
            let mut d = StreamDecoder::new();
            let mut frames = 0usize;
            for chunk in divan::black_box(&stream).chunks(4096) {
                d.push(chunk, |r| {
                    if r.is_ok() {
                        frames += 1;
                    }
                });
            }
            divan::black_box(frames)
        });
}

#[divan::bench]
fn serial_stream_decode_and_parse_reports(bencher: divan::Bencher) {
    let stream = gateway_stream();
    bencher
        .counter(BytesCount::new(stream.len()))
        .bench_local(|| {
            let mut d = StreamDecoder::new();
            let mut reports = 0usize;
            for chunk in divan::black_box(&stream).chunks(4096) {
                d.push(chunk, |r| {
                    if let Ok(lighthouse_proto::gateway::GatewayFrame::Sniffer(s)) = r
                        && let Ok(RadioFrame::Framed { payload, .. }) =
                            s.radio_frame(FcsMode::Ignore)
                    {
                        reports += payload.records().filter(|r| r.is_ok()).count();
                    }
                });
            }
            divan::black_box(reports)
        });
}

#[divan::bench(args = [1, 4, 9])]
fn radio_frame_decoder(bencher: divan::Bencher, reports: usize) {
    let frames: Vec<Vec<u8>> = (0..256u32).map(|s| psdu(s as u8, reports)).collect();
    bencher
        .counter(ItemsCount::new(frames.len()))
        .bench_local(|| {
            let mut n = 0usize;
            for f in divan::black_box(&frames) {
                if let Ok(RadioFrame::Framed { payload, .. }) = RadioFrame::parse(f, FcsMode::Check)
                {
                    n += payload.records().filter(|r| r.is_ok()).count();
                }
            }
            divan::black_box(n)
        });
}
