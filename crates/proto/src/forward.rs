//! The forwarded-frames batch: what a gateway forwarder puts on
//! `lighthouse/gateway/<gateway-id>/frames` for the tracker (layout in `docs/protocol.md`).
//!
//! A batch is a 16-byte header and `count` frame records, all integers big-endian:
//!
//! ```text
//! header  0..2   magic "LF"
//!         2      version (1)
//!         3      flags (0; other values are refused: a later layout)
//!         4..8   epoch: the forwarder's start nonce (a new epoch restarts the frame index)
//!         8..12  first_frame: the index of the batch's first frame in the forwarder's stream
//!         12..14 count: frame records that follow (1..=MAX_BATCH_FRAMES)
//!         14..16 reserved (0 on emit, ignored on parse)
//! record  0..8   host_ns: UNIX ns of the serial read that completed the frame (forwarder clock)
//!         8      channel (802.15.4 channel as the sniffer gave it)
//!         9..11  gateway_addr (the OpenMote's 16-bit address from the 'P' frame)
//!         11     len: PSDU bytes that follow (1..=MAX_PSDU)
//!         12..   psdu: the MAC frame including its 2 trailing FCS slots
//! ```
//!
//! Nothing may follow the last record. [`Batch::new_checked`] validates the header and every
//! record once; after it no accessor or iterator panics.
use crate::{Error, Result};

/// The magic bytes of a batch.
pub const MAGIC: [u8; 2] = *b"LF";
/// The layout version this module reads and writes.
pub const VERSION: u8 = 1;
/// Bytes of the batch header.
pub const HEADER_LEN: usize = 16;
/// Bytes of a frame record before its PSDU.
pub const RECORD_HEADER_LEN: usize = 12;
/// The largest PSDU a record carries (802.15.4: aMaxPHYPacketSize = 127).
pub const MAX_PSDU: usize = 127;
/// The most frames one batch may carry.
pub const MAX_BATCH_FRAMES: usize = 1024;

mod field {
    pub type Field = core::ops::Range<usize>;
    pub const MAGIC: Field = 0..2;
    pub const VERSION: usize = 2;
    pub const FLAGS: usize = 3;
    pub const EPOCH: Field = 4..8;
    pub const FIRST_FRAME: Field = 8..12;
    pub const COUNT: Field = 12..14;
    pub const HOST_NS: Field = 0..8;
    pub const CHANNEL: usize = 8;
    pub const GATEWAY_ADDR: Field = 9..11;
    pub const LEN: usize = 11;
}

fn be_u32(b: &[u8]) -> u32 {
    u32::from_be_bytes([b[0], b[1], b[2], b[3]])
}

/// A zero-copy view of a batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Batch<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Batch<T> {
    /// A view without checks (accessors may panic on a short buffer).
    pub const fn new_unchecked(buffer: T) -> Batch<T> {
        Batch { buffer }
    }

    /// A view of a batch whose header and every record check out.
    pub fn new_checked(buffer: T) -> Result<Batch<T>> {
        let batch = Batch::new_unchecked(buffer);
        batch.check_len()?;
        Ok(batch)
    }

    /// Checks the header (magic, version, flags, count) and that the records fill the buffer
    /// exactly, each with a PSDU of 1..=[`MAX_PSDU`] bytes.
    pub fn check_len(&self) -> Result<()> {
        let b = self.buffer.as_ref();
        if b.len() < HEADER_LEN {
            return Err(Error::Truncated);
        }
        if b[field::MAGIC] != MAGIC {
            return Err(Error::Malformed);
        }
        if b[field::VERSION] != VERSION {
            return Err(Error::UnknownVersion(b[field::VERSION]));
        }
        if b[field::FLAGS] != 0 {
            return Err(Error::Unsupported);
        }
        let count = usize::from(u16::from_be_bytes([b[12], b[13]]));
        if count == 0 || count > MAX_BATCH_FRAMES {
            return Err(Error::Malformed);
        }
        let mut at = HEADER_LEN;
        for _ in 0..count {
            let rest = &b[at..];
            if rest.len() < RECORD_HEADER_LEN {
                return Err(Error::Truncated);
            }
            let len = usize::from(rest[field::LEN]);
            if len == 0 || len > MAX_PSDU {
                return Err(Error::Malformed);
            }
            if rest.len() < RECORD_HEADER_LEN + len {
                return Err(Error::Truncated);
            }
            at += RECORD_HEADER_LEN + len;
        }
        if at != b.len() {
            return Err(Error::Malformed);
        }
        Ok(())
    }

    /// The buffer back.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The forwarder's start nonce.
    pub fn epoch(&self) -> u32 {
        be_u32(&self.buffer.as_ref()[field::EPOCH])
    }

    /// The index of the first frame in the forwarder's stream.
    pub fn first_frame(&self) -> u32 {
        be_u32(&self.buffer.as_ref()[field::FIRST_FRAME])
    }

    /// Frame records in the batch.
    pub fn count(&self) -> u16 {
        let b = &self.buffer.as_ref()[field::COUNT];
        u16::from_be_bytes([b[0], b[1]])
    }

    /// The frame records, in order.
    pub fn frames(&self) -> Frames<'_> {
        Frames {
            rest: self.buffer.as_ref().get(HEADER_LEN..).unwrap_or(&[]),
        }
    }
}

/// One forwarded radio frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRepr<'a> {
    /// UNIX ns of the serial read, on the forwarder's clock.
    pub host_ns: u64,
    /// The radio channel.
    pub channel: u8,
    /// The OpenMote's 16-bit address.
    pub gateway_addr: u16,
    /// The MAC frame with its 2 FCS slots.
    pub psdu: &'a [u8],
}

impl FrameRepr<'_> {
    /// Bytes of this record.
    pub const fn buffer_len(&self) -> usize {
        RECORD_HEADER_LEN + self.psdu.len()
    }

    /// Writes the record into `out`; the PSDU must be 1..=[`MAX_PSDU`] bytes.
    pub fn emit(&self, out: &mut [u8]) -> Result<usize> {
        if self.psdu.is_empty() || self.psdu.len() > MAX_PSDU {
            return Err(Error::TooLong);
        }
        let n = self.buffer_len();
        let out = out.get_mut(..n).ok_or(Error::BufferTooSmall)?;
        out[field::HOST_NS].copy_from_slice(&self.host_ns.to_be_bytes());
        out[field::CHANNEL] = self.channel;
        out[field::GATEWAY_ADDR].copy_from_slice(&self.gateway_addr.to_be_bytes());
        out[field::LEN] = self.psdu.len() as u8;
        out[RECORD_HEADER_LEN..].copy_from_slice(self.psdu);
        Ok(n)
    }
}

/// The header of a batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchRepr {
    /// The forwarder's start nonce.
    pub epoch: u32,
    /// The index of the first frame.
    pub first_frame: u32,
    /// Frame records that follow.
    pub count: u16,
}

impl BatchRepr {
    /// Bytes of the header.
    pub const fn buffer_len() -> usize {
        HEADER_LEN
    }

    /// The header of a checked batch.
    pub fn parse<T: AsRef<[u8]>>(batch: &Batch<T>) -> Result<BatchRepr> {
        batch.check_len()?;
        Ok(BatchRepr {
            epoch: batch.epoch(),
            first_frame: batch.first_frame(),
            count: batch.count(),
        })
    }

    /// Writes the header into the first [`HEADER_LEN`] bytes of `out` (which must hold them).
    pub fn emit(&self, out: &mut [u8; HEADER_LEN]) {
        out[field::MAGIC].copy_from_slice(&MAGIC);
        out[field::VERSION] = VERSION;
        out[field::FLAGS] = 0;
        out[field::EPOCH].copy_from_slice(&self.epoch.to_be_bytes());
        out[field::FIRST_FRAME].copy_from_slice(&self.first_frame.to_be_bytes());
        out[field::COUNT].copy_from_slice(&self.count.to_be_bytes());
        out[14] = 0;
        out[15] = 0;
    }
}

/// The records of a batch (from [`Batch::frames`]): ends at the first record that does not
/// fit (none does in a checked batch).
#[derive(Debug, Clone)]
pub struct Frames<'a> {
    rest: &'a [u8],
}

impl<'a> Iterator for Frames<'a> {
    type Item = FrameRepr<'a>;

    fn next(&mut self) -> Option<FrameRepr<'a>> {
        let rest = self.rest;
        let head = rest.get(..RECORD_HEADER_LEN)?;
        let len = usize::from(head[field::LEN]);
        let psdu = rest.get(RECORD_HEADER_LEN..RECORD_HEADER_LEN + len)?;
        let mut ns = [0u8; 8];
        ns.copy_from_slice(&head[field::HOST_NS]);
        self.rest = &rest[RECORD_HEADER_LEN + len..];
        Some(FrameRepr {
            host_ns: u64::from_be_bytes(ns),
            channel: head[field::CHANNEL],
            gateway_addr: u16::from_be_bytes([head[9], head[10]]),
            psdu,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A batch of two frames: epoch 0x01020304, frames 7 and 8.
    static BATCH: [u8; 16 + 12 + 3 + 12 + 1] = [
        b'L', b'F', 1, 0, 0x01, 0x02, 0x03, 0x04, 0, 0, 0, 7, 0, 2, 0, 0, //
        0, 0, 0, 0, 0, 0, 0x01, 0x00, 11, 0xAB, 0xCD, 3, 0x41, 0x88, 0x05, //
        0, 0, 0, 0, 0, 0, 0x02, 0x00, 26, 0x00, 0x01, 1, 0xFF,
    ];

    #[test]
    fn deconstruct() {
        let batch = Batch::new_checked(&BATCH[..]).unwrap();
        assert_eq!(batch.epoch(), 0x0102_0304);
        assert_eq!(batch.first_frame(), 7);
        assert_eq!(batch.count(), 2);
        let frames: Vec<_> = batch.frames().collect();
        assert_eq!(
            frames,
            [
                FrameRepr {
                    host_ns: 0x100,
                    channel: 11,
                    gateway_addr: 0xABCD,
                    psdu: &[0x41, 0x88, 0x05],
                },
                FrameRepr {
                    host_ns: 0x200,
                    channel: 26,
                    gateway_addr: 1,
                    psdu: &[0xFF],
                },
            ]
        );
    }

    #[test]
    fn construct() {
        let mut out = vec![0u8; BATCH.len()];
        let mut header = [0u8; HEADER_LEN];
        BatchRepr {
            epoch: 0x0102_0304,
            first_frame: 7,
            count: 2,
        }
        .emit(&mut header);
        out[..HEADER_LEN].copy_from_slice(&header);
        let batch = Batch::new_checked(&BATCH[..]).unwrap();
        let mut at = HEADER_LEN;
        for frame in batch.frames() {
            at += frame.emit(&mut out[at..]).unwrap();
        }
        assert_eq!(out, BATCH);
    }

    #[test]
    fn bad_batches_are_typed_errors() {
        let check = |b: &[u8]| Batch::new_checked(b).map(|_| ());
        assert_eq!(check(&BATCH[..10]), Err(Error::Truncated));
        assert_eq!(check(&BATCH[..BATCH.len() - 1]), Err(Error::Truncated));
        let mut b = BATCH;
        b[0] = b'X';
        assert_eq!(check(&b), Err(Error::Malformed));
        let mut b = BATCH;
        b[2] = 2;
        assert_eq!(check(&b), Err(Error::UnknownVersion(2)));
        let mut b = BATCH;
        b[3] = 1;
        assert_eq!(check(&b), Err(Error::Unsupported));
        let mut b = BATCH;
        b[13] = 0;
        assert_eq!(check(&b), Err(Error::Malformed));
        let mut b = BATCH;
        b[13] = 1; // one record declared, two present
        assert_eq!(check(&b), Err(Error::Malformed));
        let mut b = BATCH;
        b[16 + 11] = 0; // an empty PSDU
        assert_eq!(check(&b), Err(Error::Malformed));
        let mut long = BATCH.to_vec();
        long[16 + 11] = 200;
        assert_eq!(check(&long), Err(Error::Malformed));
        assert_eq!(
            FrameRepr {
                host_ns: 0,
                channel: 0,
                gateway_addr: 0,
                psdu: &[0; 128],
            }
            .emit(&mut [0u8; 200]),
            Err(Error::TooLong)
        );
    }

    proptest! {
        #[test]
        fn round_trip(
            epoch: u32,
            first: u32,
            frames in proptest::collection::vec(
                (any::<u64>(), any::<u8>(), any::<u16>(), proptest::collection::vec(any::<u8>(), 1..=MAX_PSDU)),
                1..20,
            ),
        ) {
            let mut out = vec![0u8; HEADER_LEN];
            let mut header = [0u8; HEADER_LEN];
            BatchRepr { epoch, first_frame: first, count: frames.len() as u16 }.emit(&mut header);
            out.copy_from_slice(&header);
            for (host_ns, channel, gateway_addr, psdu) in &frames {
                let repr = FrameRepr { host_ns: *host_ns, channel: *channel, gateway_addr: *gateway_addr, psdu };
                let at = out.len();
                out.resize(at + repr.buffer_len(), 0);
                prop_assert_eq!(repr.emit(&mut out[at..]), Ok(repr.buffer_len()));
            }
            let batch = Batch::new_checked(&out[..]).unwrap();
            prop_assert_eq!(BatchRepr::parse(&batch).unwrap(), BatchRepr { epoch, first_frame: first, count: frames.len() as u16 });
            let back: Vec<_> = batch.frames().map(|f| (f.host_ns, f.channel, f.gateway_addr, f.psdu.to_vec())).collect();
            prop_assert_eq!(back, frames);
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            if let Ok(batch) = Batch::new_checked(&bytes[..]) {
                prop_assert_eq!(batch.frames().count(), usize::from(batch.count()));
            }
            // the iterator alone (unchecked) stops instead of panicking
            let _ = Frames { rest: &bytes }.count();
        }
    }
}
