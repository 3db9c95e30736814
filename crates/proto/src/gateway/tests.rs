//! Tests of [`crate::gateway`]: static byte fixtures, emit/parse round trips, proptests.

use super::*;
use proptest::prelude::*;
use std::vec::Vec;

/// An owned copy of a decoded frame, for comparisons.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Owned {
    Sniffer {
        addr: u16,
        psdu: Vec<u8>,
        channel: u8,
    },
    Other {
        kind: u8,
        body: Vec<u8>,
    },
    Err(Error),
}

pub(crate) fn own(r: Result<GatewayFrame<'_>>) -> Owned {
    match r {
        Ok(GatewayFrame::Sniffer(s)) => Owned::Sniffer {
            addr: s.gateway_addr,
            psdu: s.psdu.to_vec(),
            channel: s.channel,
        },
        Ok(GatewayFrame::Data(b)) => Owned::Other {
            kind: kind::DATA,
            body: b.to_vec(),
        },
        Ok(GatewayFrame::Status(b)) => Owned::Other {
            kind: kind::STATUS,
            body: b.to_vec(),
        },
        Ok(GatewayFrame::Log { level, text }) => Owned::Other {
            kind: level,
            body: text.to_vec(),
        },
        Ok(GatewayFrame::Unknown { kind, body }) => Owned::Other {
            kind,
            body: body.to_vec(),
        },
        Err(e) => Owned::Err(e),
    }
}

/// Decodes `stream` pushed in chunks cut at `cuts` (taken modulo the length, sorted).
fn decode_chunked(stream: &[u8], cuts: &[usize]) -> (Vec<Owned>, StreamDecoder) {
    let mut cuts: Vec<usize> = cuts.iter().map(|c| c % (stream.len() + 1)).collect();
    cuts.sort_unstable();
    let mut d = StreamDecoder::new();
    let mut got = Vec::new();
    let mut last = 0;
    for c in cuts.into_iter().chain([stream.len()]) {
        d.push(&stream[last..c], |r| got.push(own(r)));
        last = c;
    }
    (got, d)
}

fn decode_all<const N: usize>(d: &mut StreamDecoder<N>, bytes: &[u8]) -> Vec<Owned> {
    let mut v = Vec::new();
    d.push(bytes, |r| v.push(own(r)));
    v
}

#[test]
fn crc_x25_conventions() {
    // CRC-16/X-25 check value, and the good residue over data + LE FCS
    assert_eq!(fcs16(b"123456789"), 0x906E);
    let mut data = b"123456789".to_vec();
    data.extend_from_slice(&0x906Eu16.to_le_bytes());
    let raw = crc::Crc::<u16>::new(&crc::Algorithm {
        xorout: 0,
        ..crc::CRC_16_IBM_SDLC
    });
    assert_eq!(raw.checksum(&data), HDLC_GOOD_RESIDUE);
}

#[test]
fn escapes_both_layers() {
    // data frame with body [0x7E, 0x7D, 0x11, 0x12, 0x13, 0x41]
    let body = [0x7E, 0x7D, 0x11, 0x12, 0x13, 0x41];
    let mut out = [0u8; 64];
    let n = encode_frame(kind::DATA, &[&body], true, &mut out).unwrap();
    let fcs = fcs16(&[b'D', 0x7E, 0x7D, 0x11, 0x12, 0x13, 0x41]).to_le_bytes();
    let mut want = std::vec![
        0x7E, b'D', 0x7D, 0x5E, 0x7D, 0x5D, 0x12, 0x01, 0x12, 0x02, 0x12, 0x03, 0x41
    ];
    for b in fcs {
        match b {
            0x7E | 0x7D => want.extend([0x7D, b ^ 0x20]),
            0x11..=0x13 => want.extend([0x12, b ^ 0x10]),
            b => want.push(b),
        }
    }
    want.push(0x7E);
    assert_eq!(&out[..n], &want[..]);
    let mut d = StreamDecoder::new();
    assert_eq!(
        decode_all(&mut d, &out[..n]),
        [Owned::Other {
            kind: b'D',
            body: body.to_vec()
        }]
    );
    assert_eq!(
        encode_frame(kind::DATA, &[&body], true, &mut out[..n - 1]),
        Err(Error::BufferTooSmall)
    );
}

#[test]
fn flow_control_bytes_are_dropped() {
    let mut out = [0u8; 64];
    let n = encode_frame(kind::STATUS, &[&[1, 2, 3]], true, &mut out).unwrap();
    // insert bare XON / XOFF anywhere inside the frame
    let mut noisy = out[..2].to_vec();
    noisy.extend([XON, XOFF]);
    noisy.extend_from_slice(&out[2..n - 1]);
    noisy.push(XOFF);
    noisy.push(0x7E);
    let mut d = StreamDecoder::new();
    assert_eq!(
        decode_all(&mut d, &noisy),
        [Owned::Other {
            kind: b'S',
            body: std::vec![1, 2, 3]
        }]
    );
}

#[test]
fn garbage_resync_and_counted_errors() {
    let mut good = [0u8; 64];
    let n = encode_sniffer(0x1234, &[0x41, 0x88, 0x00, 0x00], 20, &mut good).unwrap();
    let mut stream = std::vec![0x55, 0xAA, 0x01]; // before first flag: skipped
    stream.extend_from_slice(&good[..n]);
    stream.extend([0x99, 0x98, 0x97, 0x96]); // garbage between frames: one CRC error
    stream.extend_from_slice(&good[..n]);
    let mut corrupt = good[..n].to_vec();
    corrupt[3] ^= 0x01;
    stream.extend_from_slice(&corrupt); // bad CRC
    stream.extend([0x7E, 0x7D, 0x7E]); // ends inside an escape: malformed
    stream.extend([0x7E, 0x44, 0x7E]); // 1 byte: truncated
    stream.extend_from_slice(&good[..n]);
    let mut d = StreamDecoder::new();
    let v = decode_all(&mut d, &stream);
    let s = Owned::Sniffer {
        addr: 0x1234,
        psdu: std::vec![0x41, 0x88, 0, 0],
        channel: 20,
    };
    assert_eq!(
        v,
        [
            s.clone(),
            Owned::Err(Error::BadChecksum),
            s.clone(),
            Owned::Err(Error::BadChecksum),
            Owned::Err(Error::Malformed),
            Owned::Err(Error::Truncated),
            s
        ]
    );
    let st = d.stats();
    assert_eq!(st.frames, 3);
    assert_eq!(st.crc_errors, 2);
    assert_eq!(st.malformed, 2);
    assert_eq!(st.skipped, 3);
    assert_eq!(st.bytes, stream.len() as u64);
}

#[test]
fn too_long_is_bounded_and_recovers() {
    let mut d: StreamDecoder<16> = StreamDecoder::with_capacity();
    let mut out = [0u8; 128];
    let n = encode_frame(kind::DATA, &[&[0u8; 40]], true, &mut out).unwrap();
    let m = encode_frame(kind::DATA, &[&[9u8; 5]], true, &mut out[n..]).unwrap();
    let v = decode_all(&mut d, &out[..n + m]);
    assert_eq!(
        v,
        [
            Owned::Err(Error::TooLong),
            Owned::Other {
                kind: b'D',
                body: std::vec![9; 5]
            }
        ]
    );
    assert_eq!(d.stats().too_long, 1);
}

#[test]
fn sniffer_too_short_and_unknown_type() {
    let mut out = [0u8; 64];
    let n = encode_frame(kind::SNIFFER, &[&[1, 2, 3]], true, &mut out).unwrap();
    let m = encode_frame(b'Z', &[&[7]], true, &mut out[n..]).unwrap();
    let mut d = StreamDecoder::new();
    let v = decode_all(&mut d, &out[..n + m]);
    assert_eq!(
        v,
        [
            Owned::Err(Error::Truncated),
            Owned::Other {
                kind: b'Z',
                body: std::vec![7]
            }
        ]
    );
    assert_eq!((d.stats().unknown, d.stats().malformed), (1, 1));
}

#[test]
fn cc2538_status_slots() {
    let psdu = [0x41, 0x88, 0xD6, 0x80 | 0x6A];
    let s = SnifferFrame {
        gateway_addr: 1,
        psdu: &psdu,
        channel: 11,
    };
    assert_eq!(s.cc2538_status(), Some((-42, true, 0x6A)));
    let s = SnifferFrame {
        gateway_addr: 1,
        psdu: &[0x05],
        channel: 11,
    };
    assert_eq!(s.cc2538_status(), None);
}

#[test]
fn without_xonxoff_bytes_pass_through() {
    let mut out = [0u8; 64];
    let n = encode_frame(kind::DATA, &[&[0x11, 0x13, 0x12]], false, &mut out).unwrap();
    assert_eq!(&out[..5], &[0x7E, b'D', 0x11, 0x13, 0x12]);
    let mut d = StreamDecoder::new();
    d.set_xonxoff(false);
    assert_eq!(
        decode_all(&mut d, &out[..n]),
        [Owned::Other {
            kind: b'D',
            body: std::vec![0x11, 0x13, 0x12]
        }]
    );
}

fn frames() -> impl Strategy<Value = Vec<(u8, Vec<u8>)>> {
    proptest::collection::vec(
        (
            prop_oneof![Just(b'D'), Just(b'S'), Just(b'I'), Just(b'Q')],
            proptest::collection::vec(
                prop_oneof![
                    any::<u8>(),
                    Just(0x7E),
                    Just(0x7D),
                    Just(0x11),
                    Just(0x12),
                    Just(0x13)
                ],
                0..80,
            ),
        ),
        0..8,
    )
}

proptest! {
    #[test]
    fn encode_decode_any_chunking(fs in frames(), cuts in proptest::collection::vec(any::<usize>(), 0..10)) {
        let mut stream = Vec::new();
        for (k, body) in &fs {
            let mut out = std::vec![0u8; max_encoded_len(body.len())];
            let n = encode_frame(*k, &[body], true, &mut out).unwrap();
            stream.extend_from_slice(&out[..n]);
        }
        let want: Vec<Owned> = fs.iter().map(|(k, b)| Owned::Other { kind: *k, body: b.clone() }).collect();
        let mut whole = StreamDecoder::new();
        prop_assert_eq!(&decode_all(&mut whole, &stream), &want);
        // random chunking gives the same frames
        let (got, d) = decode_chunked(&stream, &cuts);
        prop_assert_eq!(&got, &want);
        prop_assert_eq!(d.stats(), whole.stats());
    }

    #[test]
    fn sniffer_round_trip(addr: u16, psdu in proptest::collection::vec(any::<u8>(), 2..128), ch in 11u8..27) {
        let mut out = [0u8; 300];
        let n = encode_sniffer(addr, &psdu, ch, &mut out).unwrap();
        let mut d = StreamDecoder::new();
        prop_assert_eq!(decode_all(&mut d, &out[..n]), std::vec![Owned::Sniffer { addr, psdu, channel: ch }]);
    }

    #[test]
    fn garbage_and_frames_any_chunking(
        fs in frames(),
        garbage in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..30), 8),
        cuts in proptest::collection::vec(any::<usize>(), 0..10),
    ) {
        // garbage before, between and after good frames: chunking never changes the output,
        // and every good frame still comes out
        let mut stream = Vec::new();
        for (i, (k, body)) in fs.iter().enumerate() {
            stream.extend_from_slice(&garbage[i % 8]);
            let mut out = std::vec![0u8; max_encoded_len(body.len())];
            let n = encode_frame(*k, &[body], true, &mut out).unwrap();
            stream.extend_from_slice(&out[..n]);
        }
        stream.extend_from_slice(&garbage[7]);
        let mut whole = StreamDecoder::new();
        let all = decode_all(&mut whole, &stream);
        let good: Vec<Owned> = fs.iter().map(|(k, b)| Owned::Other { kind: *k, body: b.clone() }).collect();
        let oks: Vec<Owned> = all.iter().filter(|o| !matches!(o, Owned::Err(_))).cloned().collect();
        // garbage can only add frames (a garbage run that happens to carry a valid CRC), never lose one
        let mut it = oks.iter();
        for g in &good {
            prop_assert!(it.any(|o| o == g), "lost frame {:?}", g);
        }
        let (got, d) = decode_chunked(&stream, &cuts);
        prop_assert_eq!(&got, &all);
        prop_assert_eq!(d.stats(), whole.stats());
    }

    #[test]
    fn random_bytes_never_panic(chunks in proptest::collection::vec(proptest::collection::vec(
        prop_oneof![any::<u8>(), Just(0x7E), Just(0x7D), Just(0x12)], 0..300), 0..6)) {
        let mut d: StreamDecoder<64> = StreamDecoder::with_capacity();
        let mut oks = 0u64;
        let mut errs = 0u64;
        for c in &chunks {
            d.push(c, |r| if r.is_ok() { oks += 1 } else { errs += 1 });
        }
        let s = d.stats();
        prop_assert_eq!(s.frames, oks);
        prop_assert_eq!(s.errors(), errs);
    }
}

proptest! {
    #[test]
    fn log_text_displays_as_lossy_trimmed_utf8(text in proptest::collection::vec(prop_oneof![any::<u8>(), Just(b' '), Just(b'\n'), Just(0xC3), Just(0xA9)], 0..24)) {
        let frame = GatewayFrame::Log { level: kind::INFO, text: &text };
        let expect = std::format!("log I {}", std::string::String::from_utf8_lossy(&text).trim_end());
        prop_assert_eq!(std::format!("{frame}"), expect);
    }
}
