//! Fuzz the gateway serial stream decoder: never panics, chunking does not change the frames or
//! the counters, and every good frame re-encodes and decodes to itself.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lighthouse_proto::gateway::{self, GatewayFrame, StreamDecoder};
use lighthouse_proto::radio::FcsMode;

/// An owned summary of one decoder output.
#[derive(Debug, PartialEq, Eq)]
enum Out {
    Frame { kind: u8, body: Vec<u8> },
    Err(lighthouse_proto::Error),
}

fn own(r: lighthouse_proto::Result<GatewayFrame<'_>>) -> Out {
    match r {
        Ok(GatewayFrame::Sniffer(s)) => {
            // the sniffed PSDU goes through the radio parser as well: must not panic
            for mode in [FcsMode::Check, FcsMode::Ignore, FcsMode::Absent] {
                if let Ok(lighthouse_proto::radio::RadioFrame::Framed { payload, .. }) =
                    s.radio_frame(mode)
                {
                    payload.records().for_each(drop);
                }
            }
            let mut body = s.gateway_addr.to_be_bytes().to_vec();
            body.extend_from_slice(s.psdu);
            body.push(s.channel);
            Out::Frame {
                kind: gateway::kind::SNIFFER,
                body,
            }
        }
        Ok(GatewayFrame::Data(b)) => Out::Frame {
            kind: gateway::kind::DATA,
            body: b.to_vec(),
        },
        Ok(GatewayFrame::Status(b)) => Out::Frame {
            kind: gateway::kind::STATUS,
            body: b.to_vec(),
        },
        Ok(GatewayFrame::Log { level, text }) => Out::Frame {
            kind: level,
            body: text.to_vec(),
        },
        Ok(GatewayFrame::Unknown { kind, body }) => Out::Frame {
            kind,
            body: body.to_vec(),
        },
        Err(e) => Out::Err(e),
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&first, bytes)) = data.split_first() else {
        return;
    };
    let chunk = first as usize % 64 + 1;

    let mut whole = StreamDecoder::new();
    let mut a = Vec::new();
    whole.push(bytes, |r| a.push(own(r)));

    let mut chunked = StreamDecoder::new();
    let mut b = Vec::new();
    for c in bytes.chunks(chunk) {
        chunked.push(c, |r| b.push(own(r)));
    }
    assert_eq!(a, b);
    assert_eq!(whole.stats(), chunked.stats());
    let stats = whole.stats();
    assert_eq!(stats.bytes, bytes.len() as u64);
    assert_eq!(stats.frames + stats.errors(), a.len() as u64);

    // good frames survive an encode -> decode round trip
    for out in &a {
        if let Out::Frame { kind, body } = out {
            let mut enc = vec![0u8; gateway::max_encoded_len(body.len())];
            let n = gateway::encode_frame(*kind, &[body], true, &mut enc)
                .expect("max_encoded_len is enough");
            let mut d = StreamDecoder::new();
            let mut back = Vec::new();
            d.push(&enc[..n], |r| back.push(own(r)));
            assert_eq!(back.len(), 1);
            assert_eq!(&back[0], out);
        }
    }
});
