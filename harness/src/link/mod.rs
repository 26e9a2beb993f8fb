//! Links between the host harness and a controller node.
//!
//! - [`NodeLink`]: the node behind two byte streams, the host link and the sensor/actuator
//!   bus ([`Channel`]). [`InProcessLink`] runs a firmware-core [`Endpoint`] in this process;
//!   the bytes are exactly those a serial line would carry.
//! - [`FaultInjector`]: a seeded, frame-level fault injector in the manner of smoltcp's
//!   `FaultInjector` — drop, corrupt (one byte XOR a non-zero mask, so a corrupted frame may
//!   also split in two), duplicate, delay (reordering).
//! - [`FaultyLink`]: a [`NodeLink`] wrapped with two injectors on its host link (host →
//!   node and node → host), as smoltcp wraps a device in a faulty device; whatever the link
//!   inside (in process, QEMU). It keeps what was sent under each sequence number, so a
//!   receiver can tell an intact frame from a corrupted one that got through.
//!
//! The sensor/actuator bus is not faulted: on hardware it is on-board wiring, and the tube
//! guarantee assumes a command every control period.

use crate::Error;
use firmware_core::model::Model;
use firmware_core::node::{Channel, Endpoint};
use firmware_core::protocol::{decode_frame, encode_frame, Frame, MAX_FRAME};
use firmware_core::Real;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::HashMap;

pub mod elf;
pub mod qemu;

/// The node's own timing of one exchange (the firmware image's timing record, in SysTick
/// ticks of its core clock; see `firmware/src/lib.rs`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ExchangeTiming {
    /// All processing of the exchange (UART waits excluded).
    pub work_ticks: u32,
    /// From the last byte of the bus Measurement frame to its Command frame encoded (0 when
    /// the exchange had no measurement).
    pub command_ticks: u32,
    /// The background work (identification).
    pub identify_ticks: u32,
    /// An SMID update completed in this exchange.
    pub update_completed: bool,
    /// An SMID update is still running after it.
    pub update_running: bool,
}

/// What the node sent back during one [`NodeLink::exchange`].
#[derive(Clone, Debug, Default)]
pub struct Replies {
    /// Bytes on the host link.
    pub host: Vec<u8>,
    /// Bytes on the bus.
    pub bus: Vec<u8>,
    /// Frames the node accepted on the host link, when the link can see them (in-process
    /// only; the bus is not faulted, so its frames are not collected).
    pub accepted_by_node: Vec<Frame>,
    /// The node's timing record, when the link carries one (the firmware image).
    pub timing: Option<ExchangeTiming>,
}

/// A node reachable over two byte streams.
pub trait NodeLink {
    /// Delivers `host` bytes, then `bus` bytes, to the node and returns what it answered
    /// once it has processed them all.
    fn exchange(&mut self, host: &[u8], bus: &[u8]) -> Result<Replies, Error>;
    /// Static memory of the node (bytes), when known.
    fn node_static_bytes(&self) -> Option<usize>;
}

/// A firmware-core endpoint in this process.
pub struct InProcessLink<
    T: Real,
    Mo,
    const M: usize,
    const P: usize,
    const W: usize,
    const S: usize,
    const N: usize,
> {
    /// The node and its receivers.
    pub endpoint: Endpoint<T, Mo, M, P, W, S, N>,
}

impl<
        T: Real,
        Mo: Model<T, M, P>,
        const M: usize,
        const P: usize,
        const W: usize,
        const S: usize,
        const N: usize,
    > NodeLink for InProcessLink<T, Mo, M, P, W, S, N>
{
    /// The host bytes, then the bus bytes, then the node's background work of the period
    /// ([`Endpoint::idle`]), exactly as the firmware image serves an exchange.
    fn exchange(&mut self, host: &[u8], bus: &[u8]) -> Result<Replies, Error> {
        let mut r = Replies::default();
        for (ch, bytes) in [(Channel::Host, host), (Channel::Bus, bus)] {
            let Replies {
                host: h,
                bus: b,
                accepted_by_node: a,
                ..
            } = &mut r;
            self.endpoint.receive(
                ch,
                bytes,
                |f| {
                    if ch == Channel::Host {
                        a.push(f.clone());
                    }
                },
                |out, bytes| match out {
                    Channel::Host => h.extend_from_slice(bytes),
                    Channel::Bus => b.extend_from_slice(bytes),
                },
            );
        }
        let Replies {
            host: h, bus: b, ..
        } = &mut r;
        self.endpoint.idle(|out, bytes| match out {
            Channel::Host => h.extend_from_slice(bytes),
            Channel::Bus => b.extend_from_slice(bytes),
        });
        Ok(r)
    }
    fn node_static_bytes(&self) -> Option<usize> {
        Some(std::mem::size_of::<Endpoint<T, Mo, M, P, W, S, N>>())
    }
}

/// Fault probabilities per frame (each in `[0, 1]`) and the seed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FaultConfig {
    /// Drop the frame.
    pub drop: f64,
    /// Corrupt one byte.
    pub corrupt: f64,
    /// Send it twice.
    pub duplicate: f64,
    /// Hold it back `1..=max_delay_ticks` ticks (later frames overtake it).
    pub delay: f64,
    /// Longest delay (ticks).
    pub max_delay_ticks: u64,
    /// RNG seed (ChaCha8).
    pub seed: u64,
}

/// What the injector did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FaultStats {
    /// Frames offered.
    pub frames: u64,
    /// Dropped.
    pub dropped: u64,
    /// Corrupted.
    pub corrupted: u64,
    /// Duplicated.
    pub duplicated: u64,
    /// Delayed.
    pub delayed: u64,
}

/// A frame-level fault injector for one direction of a link.
pub struct FaultInjector {
    cfg: FaultConfig,
    rng: ChaCha8Rng,
    tick: u64,
    queue: Vec<(u64, Vec<u8>)>,
    stats: FaultStats,
}

impl FaultInjector {
    /// An injector (probabilities are clamped into `[0, 1]`).
    pub fn new(cfg: FaultConfig) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            cfg,
            tick: 0,
            queue: Vec::new(),
            stats: FaultStats::default(),
        }
    }
    /// Counters.
    pub fn stats(&self) -> FaultStats {
        self.stats
    }
    fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.random::<f64>() < p.min(1.0)
    }
    /// Offers one encoded frame (delimiter included).
    pub fn send(&mut self, frame: &[u8]) {
        self.stats.frames += 1;
        if self.chance(self.cfg.drop) {
            self.stats.dropped += 1;
            return;
        }
        let mut bytes = frame.to_vec();
        if self.chance(self.cfg.corrupt) && bytes.len() > 1 {
            let i = self.rng.random_range(0..bytes.len() - 1);
            bytes[i] ^= self.rng.random_range(1..=255u8);
            self.stats.corrupted += 1;
        }
        let due = if self.chance(self.cfg.delay) && self.cfg.max_delay_ticks > 0 {
            self.stats.delayed += 1;
            self.tick + self.rng.random_range(1..=self.cfg.max_delay_ticks)
        } else {
            self.tick
        };
        if self.chance(self.cfg.duplicate) {
            self.stats.duplicated += 1;
            self.queue.push((due, bytes.clone()));
        }
        self.queue.push((due, bytes));
    }
    /// Offers a byte stream, frame by frame (split after each `0x00`).
    pub fn send_stream(&mut self, bytes: &[u8]) {
        for frame in bytes.split_inclusive(|&b| b == 0) {
            self.send(frame);
        }
    }
    /// The bytes due now, in order of offering; then advances one tick.
    pub fn deliver(&mut self) -> Vec<u8> {
        let now = self.tick;
        let mut out = Vec::new();
        self.queue.retain(|(due, bytes)| {
            if *due <= now {
                out.extend_from_slice(bytes);
                false
            } else {
                true
            }
        });
        self.tick += 1;
        out
    }
}

/// A link through a mutable reference is a link (so a [`FaultyLink`] can wrap a borrowed
/// one).
impl<L: NodeLink + ?Sized> NodeLink for &mut L {
    fn exchange(&mut self, host: &[u8], bus: &[u8]) -> Result<Replies, Error> {
        (**self).exchange(host, bus)
    }
    fn node_static_bytes(&self) -> Option<usize> {
        (**self).node_static_bytes()
    }
}

/// Which way a frame went on the host link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Host → node.
    Down,
    /// Node → host.
    Up,
}

/// A [`NodeLink`] whose host link passes through a [`FaultInjector`] each way (seeds `seed`
/// down and `seed + 1` up); the bus is not faulted. Each exchange sends the host's bytes
/// through the down injector, delivers what is due, exchanges with the link inside, and
/// sends the node's host-link answer through the up injector.
pub struct FaultyLink<L> {
    inner: L,
    down: FaultInjector,
    up: FaultInjector,
    /// The frames as sent, by direction and sequence number (the last one under a number).
    sent: [HashMap<u16, Vec<u8>>; 2],
}

impl<L: NodeLink> FaultyLink<L> {
    /// `inner` with the faults of `cfg`.
    pub fn new(inner: L, cfg: FaultConfig) -> Self {
        Self {
            inner,
            down: FaultInjector::new(cfg),
            up: FaultInjector::new(FaultConfig {
                seed: cfg.seed.wrapping_add(1),
                ..cfg
            }),
            sent: [HashMap::new(), HashMap::new()],
        }
    }

    /// What the injectors did: `(down, up)`.
    pub fn stats(&self) -> (FaultStats, FaultStats) {
        (self.down.stats(), self.up.stats())
    }

    /// `true` when `f`, accepted by a receiver on the `way` side, is the frame sent under
    /// its sequence number (re-encoded byte for byte); `false` for a corrupted frame that
    /// got through (or one never sent).
    pub fn intact(&self, way: Direction, f: &Frame) -> bool {
        let mut buf = [0u8; MAX_FRAME];
        let sent = self.sent[way as usize].get(&f.seq);
        match encode_frame(f.seq, &f.message, &mut buf) {
            Ok(n) => sent.is_some_and(|s| s[..] == buf[..n]),
            Err(_) => false,
        }
    }

    /// Remembers every decodable frame of a clean byte stream under its sequence number.
    fn record(&mut self, way: Direction, bytes: &[u8]) {
        for frame in bytes.split_inclusive(|&b| b == 0) {
            let mut copy = frame[..frame.len().saturating_sub(1)].to_vec();
            if let Ok(f) = decode_frame(&mut copy) {
                self.sent[way as usize].insert(f.seq, frame.to_vec());
            }
        }
    }
}

impl<L: NodeLink> NodeLink for FaultyLink<L> {
    fn exchange(&mut self, host: &[u8], bus: &[u8]) -> Result<Replies, Error> {
        self.record(Direction::Down, host);
        self.down.send_stream(host);
        let delivered = self.down.deliver();
        let mut replies = self.inner.exchange(&delivered, bus)?;
        self.record(Direction::Up, &replies.host);
        self.up.send_stream(&replies.host);
        replies.host = self.up.deliver();
        Ok(replies)
    }
    fn node_static_bytes(&self) -> Option<usize> {
        self.inner.node_static_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_core::protocol::{Ack, FrameReceiver, Message};

    /// A node that answers every host-link frame with the same bytes.
    struct Echo;
    impl NodeLink for Echo {
        fn exchange(&mut self, host: &[u8], _bus: &[u8]) -> Result<Replies, Error> {
            Ok(Replies {
                host: host.to_vec(),
                ..Replies::default()
            })
        }
        fn node_static_bytes(&self) -> Option<usize> {
            None
        }
    }

    fn frame(seq: u16, acked: u16) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode_frame(seq, &Message::Ack(Ack { seq: acked }), &mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn received(bytes: &[u8]) -> Vec<Frame> {
        let mut rx = FrameReceiver::<MAX_FRAME>::new();
        let mut out = Vec::new();
        rx.feed(bytes, |r| out.extend(r.ok()));
        out
    }

    /// Without faults the wrapped link delivers every frame both ways and each is intact;
    /// a frame with another content under a sent sequence number is not, nor is one never
    /// sent; with every frame dropped nothing arrives and the stats say so.
    #[test]
    fn a_faulty_link_wraps_a_link_and_tells_intact_frames_from_others() {
        let mut clean = FaultyLink::new(Echo, FaultConfig::default());
        let sent = [frame(1, 10), frame(2, 20)].concat();
        let r = clean.exchange(&sent, &[]).unwrap();
        let back = received(&r.host);
        assert_eq!(back.len(), 2);
        for f in &back {
            assert!(clean.intact(Direction::Up, f) && clean.intact(Direction::Down, f));
        }
        let forged = received(&frame(1, 11));
        assert!(!clean.intact(Direction::Down, &forged[0]));
        let unknown = received(&frame(7, 10));
        assert!(!clean.intact(Direction::Up, &unknown[0]));
        let (down, up) = clean.stats();
        assert_eq!((down.frames, up.frames, down.dropped), (2, 2, 0));

        let mut lossy = FaultyLink::new(
            Echo,
            FaultConfig {
                drop: 1.0,
                ..FaultConfig::default()
            },
        );
        let r = lossy.exchange(&sent, &[]).unwrap();
        assert!(r.host.is_empty());
        let (down, up) = lossy.stats();
        assert_eq!((down.frames, down.dropped, up.frames), (2, 2, 0));
    }

    #[test]
    fn injector_is_seeded_and_counts_what_it_did() {
        let cfg = FaultConfig {
            drop: 0.2,
            corrupt: 0.2,
            duplicate: 0.1,
            delay: 0.1,
            max_delay_ticks: 3,
            seed: 9,
        };
        let run = || {
            let mut f = FaultInjector::new(cfg);
            let mut out = Vec::new();
            for k in 0..1000u32 {
                f.send(&[1, 2, 3, (k % 200) as u8 + 1, 0]);
                out.extend(f.deliver());
            }
            for _ in 0..5 {
                out.extend(f.deliver());
            }
            (out, f.stats())
        };
        let (a, sa) = run();
        let (b, _) = run();
        assert_eq!(a, b);
        assert!(sa.dropped > 150 && sa.dropped < 250, "{sa:?}");
        assert!(
            sa.corrupted > 100 && sa.duplicated > 40 && sa.delayed > 40,
            "{sa:?}"
        );
        let delivered = a.iter().filter(|&&x| x == 0).count() as u64;
        // Every kept frame arrives (a corruption to 0x00 adds a delimiter), duplicates twice.
        assert!(delivered >= sa.frames - sa.dropped + sa.duplicated);
    }
}
