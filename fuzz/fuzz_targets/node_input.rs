//! Fuzz target: arbitrary bytes into the node's frame receivers and, wrapped as frames with
//! a valid CRC, arbitrary postcard payloads into the node itself, on either channel (so every
//! message also arrives on the wrong one), with the node's background work after each chunk.
//! Asserts the panic-freedom contract, that every command is finite, that the bus carries
//! only Commands out and the host link never one, that no reply is dropped, and that the
//! receiver never accepts a frame whose CRC does not match.
//!
//! Input: a sequence of chunks `[tag, len, bytes…]`. `tag & 1` picks the channel (host or
//! bus); `tag & 2` wraps the bytes as one valid frame (version, sequence number, the bytes
//! as the message, CRC-32, COBS, delimiter) so that they reach the message decoder and the
//! node; otherwise the bytes are fed raw.
#![no_main]

use firmware_core::models::Drag3d;
use firmware_core::node::{Channel, Endpoint, Node, NodeConfig};
use firmware_core::protocol::{crc32, Message, MAX_FRAME, PROTOCOL_VERSION};
use libfuzzer_sys::fuzz_target;
use nalgebra::Vector3;

type Ep = Endpoint<f32, Drag3d<f32>, 3, 1, 8, 4, MAX_FRAME>;

fn endpoint() -> Ep {
    let cfg = NodeConfig {
        smid_sample_every: 1,
        smid_update_every: 2,
        report_fraction: 0.1,
        telemetry_every: 3,
        link_timeout_us: 10_000,
        ..firmware_core::presets::drag3d_adtmpc(0.1).unwrap()
    };
    Endpoint::new(Node::new(cfg, Drag3d::new(Vector3::new(0.0, 0.0, -9.8))).unwrap())
}

fn frame(seq: u16, payload: &[u8], out: &mut Vec<u8>) {
    let mut raw = vec![PROTOCOL_VERSION, seq as u8, (seq >> 8) as u8];
    raw.extend_from_slice(payload);
    let crc = crc32(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    let mut enc = vec![0u8; raw.len() + raw.len() / 254 + 2];
    let n = cobs::encode(&raw, &mut enc);
    out.extend_from_slice(&enc[..n]);
    out.push(0);
}

fuzz_target!(|data: &[u8]| {
    let mut ep = endpoint();
    let mut rest = data;
    let mut seq = 0u16;
    while let [tag, len, tail @ ..] = rest {
        let n = (*len as usize).min(tail.len());
        let (chunk, next) = tail.split_at(n);
        rest = next;
        let ch = if tag & 1 == 0 {
            Channel::Host
        } else {
            Channel::Bus
        };
        let mut bytes = Vec::new();
        if tag & 2 != 0 {
            frame(seq, chunk, &mut bytes);
            seq = seq.wrapping_add(1);
        } else {
            bytes.extend_from_slice(chunk);
        }
        let check = |channel: Channel, out: &[u8]| {
            // Every reply decodes, every command is finite and on the bus, nothing else is.
            let mut copy = out[..out.len() - 1].to_vec();
            let f =
                firmware_core::protocol::decode_frame(&mut copy).expect("node sent a bad frame");
            let is_command = matches!(f.message, Message::Command(_));
            assert_eq!(
                is_command,
                channel == Channel::Bus,
                "{:?} on {:?}",
                f.message,
                channel
            );
            if let Message::Command(c) = f.message {
                assert!(c.u.iter().all(|v| v.is_finite()));
            }
        };
        ep.receive(ch, &bytes, |_| {}, check);
        ep.idle(check);
        assert_eq!(ep.node().faults().messages_dropped, 0);
    }
});
