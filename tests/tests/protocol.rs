//! The wire format (docs/wire-format.md): golden bytes, garbage, corruption.

use firmware_core::protocol::*;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn encode(seq: u16, m: &Message) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode_frame(seq, m, &mut buf).unwrap();
    buf[..n].to_vec()
}

fn decode_all(bytes: &[u8]) -> (Vec<Frame>, RxStats) {
    let mut rx = FrameReceiver::<MAX_FRAME>::new();
    let mut out = Vec::new();
    rx.feed(bytes, |r| {
        if let Ok(f) = r {
            out.push(f)
        }
    });
    (out, *rx.stats())
}

/// The examples of docs/wire-format.md, byte for byte (cross-checked there with an
/// independent Python client using zlib.crc32).
fn golden() -> Vec<(u16, Message, &'static str)> {
    vec![
        (
            0,
            Message::Ack(Ack { seq: 0x1234 }),
            "02 03 01 08 07 b4 24 e5 4a b3 8e 00",
        ),
        (
            1,
            Message::Hello(Hello {
                model: ModelKind::WingRock,
                model_id: 0,
                outputs: 1,
                params: 4,
                segment_capacity: 8,
                control_period_us: 1000,
            }),
            "03 03 01 01 02 01 0a 01 04 08 e8 07 7f b4 02 0f 00",
        ),
        (
            2,
            Message::Hello(Hello {
                model: ModelKind::User,
                model_id: 0x0701,
                outputs: 1,
                params: 2,
                segment_capacity: 8,
                control_period_us: 1000,
            }),
            "03 03 02 01 0d 02 81 0e 01 02 08 e8 07 d1 76 d0 93 00",
        ),
        (
            300,
            Message::Measurement(Measurement {
                t_us: 2000,
                y: values([1.0]),
                ydot: values([-0.5]),
                accel: values([0.0]),
            }),
            "08 03 2c 01 03 d0 0f 01 01 04 80 3f 01 01 01 03 bf 01 01 01 01 05 15 cf 55 eb 00",
        ),
        (
            7,
            Message::Nack(Nack {
                seq: 5,
                reason: NackReason::TubeCheckFailed,
            }),
            "03 03 07 08 08 05 07 43 3f 76 68 00",
        ),
        (
            9,
            Message::ConfigRequest(ConfigRequest),
            "03 03 09 06 0a 63 a2 f5 dc 00",
        ),
    ]
}

fn hex(b: &[u8]) -> String {
    b.iter()
        .map(|x| format!("{x:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

#[test]
fn golden_frames_encode_and_decode_byte_for_byte() {
    for (seq, msg, bytes) in golden() {
        assert_eq!(hex(&encode(seq, &msg)), bytes, "{msg:?}");
        let raw: Vec<u8> = bytes
            .split(' ')
            .map(|h| u8::from_str_radix(h, 16).unwrap())
            .collect();
        let (frames, _) = decode_all(&raw);
        assert_eq!(frames, vec![Frame { seq, message: msg }]);
    }
}

#[test]
fn each_rejection_cause_is_counted() {
    let ack = Message::Ack(Ack { seq: 1 });
    let good = encode(9, &ack);
    // CRC: flip a payload bit inside the COBS body (not a code byte: byte 4 is the tag's 0x07).
    let mut bad_crc = good.clone();
    bad_crc[4] ^= 0x40;
    // Version 1 (the previous protocol) with a correct CRC.
    let mut raw = vec![1u8, 9, 0, 7, 1];
    raw.extend_from_slice(&crc32(&raw).to_le_bytes());
    let mut version = vec![0u8; 16];
    let n = cobs::encode(&raw, &mut version);
    version.truncate(n);
    version.push(0);
    // Unknown tag 42 with a correct CRC.
    let mut raw = vec![PROTOCOL_VERSION, 9, 0, 42, 1];
    raw.extend_from_slice(&crc32(&raw).to_le_bytes());
    let mut tag = vec![0u8; 16];
    let n = cobs::encode(&raw, &mut tag);
    tag.truncate(n);
    tag.push(0);
    // Malformed: Ack tag with a missing field, correct CRC.
    let mut raw = vec![PROTOCOL_VERSION, 9, 0, 7];
    raw.extend_from_slice(&crc32(&raw).to_le_bytes());
    let mut malformed = vec![0u8; 16];
    let n = cobs::encode(&raw, &mut malformed);
    malformed.truncate(n);
    malformed.push(0);
    let short = vec![0x03, 0x01, 0x02, 0x00];
    let bad_cobs = vec![0x09, 0x01, 0x00];
    let overflow: Vec<u8> = std::iter::repeat_n(0x11, MAX_FRAME + 5)
        .chain([0])
        .collect();
    let stream: Vec<u8> = [
        &bad_crc[..],
        &version,
        &tag,
        &malformed,
        &short,
        &bad_cobs,
        &overflow,
        &good,
    ]
    .concat();
    let (frames, s) = decode_all(&stream);
    assert_eq!(frames.len(), 1);
    assert_eq!(
        (
            s.crc,
            s.version,
            s.unknown_tag,
            s.malformed,
            s.length,
            s.cobs,
            s.overflow
        ),
        (1, 1, 1, 1, 1, 1, 1),
        "{s:?}"
    );
}

fn sample_messages() -> Vec<Message> {
    let knot = Knot {
        y: values([1.5, -2.25, 1.0]),
        ydot: values([0.0, 1.0, 0.0]),
        alpha: values([2.0, 2.0, 2.0]),
    };
    vec![
        Message::Ack(Ack { seq: 77 }),
        Message::Measurement(Measurement {
            t_us: 123_456,
            y: values([0.1, 5.0, 1.0]),
            ydot: values([0.0, 1.2, -0.1]),
            accel: values([0.3, -9.8, 0.0]),
        }),
        Message::Telemetry(Telemetry {
            t_us: 5_000_000,
            plan: 3,
            s: values([0.01, -0.02, 0.0]),
            phi: values([0.3, 0.3, 0.3]),
            omega: values([0.1, 0.1, 0.1]),
            in_tube: 7,
            buffered: 4,
            faults: FaultCounters::default(),
        }),
        Message::PlanSegment(PlanSegment {
            plan: 2,
            index: 5,
            last: false,
            t0_us: 10_000_000,
            dt_us: 582_000,
            knots: (0..KNOTS_PER_SEGMENT).map(|_| knot.clone()).collect(),
        }),
        Message::ParameterBounds(ParameterBounds {
            t_us: 9,
            theta_lo: values([0.1]),
            theta_hi: values([0.2]),
            updates: 40,
        }),
    ]
}

/// The test: a million random single-byte corruptions (a random byte of a valid
/// frame XOR a random non-zero mask, which may also create a delimiter) yield no accepted
/// frame. CRC-32 catches every error burst of up to 32 bits in the decoded body; a COBS
/// code byte change can scatter errors, where the CRC's miss rate is 2⁻³².
#[test]
fn a_million_single_byte_corruptions_are_all_rejected() {
    let frames: Vec<Vec<u8>> = sample_messages()
        .iter()
        .enumerate()
        .map(|(i, m)| encode(i as u16, m))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let mut rx = FrameReceiver::<MAX_FRAME>::new();
    let mut accepted = 0u32;
    for _ in 0..1_000_000 {
        let f = &frames[rng.random_range(0..frames.len())];
        let mut bad = f.clone();
        let i = rng.random_range(0..bad.len() - 1);
        bad[i] ^= rng.random_range(1..=255u8);
        rx.feed(&bad, |r| accepted += u32::from(r.is_ok()));
    }
    assert_eq!(accepted, 0);
    assert!(rx.stats().rejected() >= 1_000_000);
    // The receiver is still in sync.
    let (ok, _) = {
        let mut n = 0;
        rx.feed(&frames[3], |r| n += usize::from(r.is_ok()));
        (n, ())
    };
    assert_eq!(ok, 1);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, rng_seed: proptest::test_runner::RngSeed::Fixed(11), ..ProptestConfig::default() })]

    /// Arbitrary bytes never panic the receiver, and it recovers for the next good frame.
    #[test]
    fn garbage_never_panics_and_the_receiver_resynchronises(garbage in proptest::collection::vec(any::<u8>(), 0..2000)) {
        let good = encode(5, &sample_messages()[1]);
        let stream: Vec<u8> = [&garbage[..], &[0u8], &good[..]].concat();
        let (frames, _) = decode_all(&stream);
        prop_assert_eq!(frames.last().map(|f| f.seq), Some(5));
    }

    /// Valid frames with arbitrary byte changes: whatever is accepted is an original frame.
    #[test]
    fn no_frame_with_a_bad_crc_is_accepted(
        which in 0usize..5,
        edits in proptest::collection::vec((any::<usize>(), 1u8..=255), 1..6),
    ) {
        let msg = sample_messages()[which].clone();
        let good = encode(which as u16, &msg);
        let mut bad = good.clone();
        for (pos, mask) in &edits {
            let i = pos % (bad.len() - 1);
            bad[i] ^= mask;
        }
        let (frames, _) = decode_all(&bad);
        if bad != good {
            prop_assert!(frames.is_empty(), "accepted {:?}", frames);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, rng_seed: proptest::test_runner::RngSeed::Fixed(12), ..ProptestConfig::default() })]

    /// The in-house COBS decoder inverts the `cobs` crate's encoder, including bodies with
    /// long zero-free runs (the 254-byte block rule).
    #[test]
    fn cobs_decoder_inverts_the_encoder(
        body in prop_oneof![
            proptest::collection::vec(any::<u8>(), 0..700),
            proptest::collection::vec(1u8..=255, 250..520),
        ]
    ) {
        let mut enc = vec![0u8; body.len() + body.len() / 254 + 2];
        let n = cobs::encode(&body, &mut enc);
        enc.truncate(n);
        prop_assert_eq!(cobs_decode_in_place(&mut enc), Some(body.len()));
        prop_assert_eq!(&enc[..body.len()], &body[..]);
    }
}

/// A frame around raw message bytes (version, seq, message, CRC, COBS, delimiter).
fn raw_frame(seq: u16, message: &[u8]) -> Vec<u8> {
    let mut raw = vec![PROTOCOL_VERSION];
    raw.extend_from_slice(&seq.to_le_bytes());
    raw.extend_from_slice(message);
    raw.extend_from_slice(&crc32(&raw).to_le_bytes());
    let mut enc = vec![0u8; raw.len() + raw.len() / 254 + 2];
    let n = cobs::encode(&raw, &mut enc);
    enc.truncate(n);
    enc.push(0);
    enc
}

/// docs/wire-format.md, "Varints": a padded (non-canonical) varint is accepted up to the
/// type's longest encoding (3 bytes for `u16`, 5 for `u32`); a value beyond the type, or a
/// longer encoding, makes the frame `malformed`.
#[test]
fn varints_padded_are_accepted_overlong_or_overflowing_are_malformed() {
    let ack = |seq| Some(Message::Ack(Ack { seq }));
    for (msg, want) in [
        (vec![7u8, 0x05], ack(5)),
        (vec![7, 0x85, 0x00], ack(5)),
        (vec![7, 0x85, 0x80, 0x00], ack(5)),
        (vec![7, 0xff, 0xff, 0x03], ack(u16::MAX)),
        (vec![7, 0xff, 0xff, 0x07], None),
        (vec![7, 0x85, 0x80, 0x80, 0x00], None),
    ] {
        let (frames, stats) = decode_all(&raw_frame(1, &msg));
        assert_eq!(
            frames.first().map(|f| f.message.clone()),
            want,
            "{msg:02x?}"
        );
        assert_eq!(stats.malformed, u32::from(want.is_none()), "{msg:02x?}");
    }
    // u32 (a Fault's time): five bytes at most.
    let fault = |bytes: &[u8]| {
        let mut m = vec![9u8];
        m.extend_from_slice(bytes);
        m.push(0); // FaultCode 0
        decode_all(&raw_frame(1, &m)).0.len()
    };
    assert_eq!(fault(&[0x80, 0x80, 0x80, 0x80, 0x00]), 1);
    assert_eq!(fault(&[0x80, 0x80, 0x80, 0x80, 0x80, 0x00]), 0);
    assert_eq!(fault(&[0xff, 0xff, 0xff, 0xff, 0x0f]), 1);
    assert_eq!(fault(&[0xff, 0xff, 0xff, 0xff, 0x1f]), 0);
}

/// docs/wire-format.md: the largest encoded frame, delimiter included, is `MAX_FRAME` bytes,
/// and a full PlanSegment is the largest message.
#[test]
fn the_largest_frame_is_max_frame_bytes() {
    assert_eq!(MAX_FRAME, 394);
    let knot = Knot {
        y: values([f32::MAX; 3]),
        ydot: values([f32::MAX; 3]),
        alpha: values([f32::MAX; 3]),
    };
    let seg = Message::PlanSegment(PlanSegment {
        plan: u16::MAX,
        index: u16::MAX,
        last: true,
        t0_us: u32::MAX,
        dt_us: u32::MAX,
        knots: (0..KNOTS_PER_SEGMENT).map(|_| knot.clone()).collect(),
    });
    let f = encode(u16::MAX, &seg);
    assert!(f.len() <= MAX_FRAME, "{}", f.len());
    let report = Message::ConfigReport(ConfigReport {
        model: ModelKind::User,
        model_id: u16::MAX,
        outputs: 3,
        params: 4,
        segment_capacity: 255,
        control_period_us: u32::MAX,
        link_timeout_us: u32::MAX,
        telemetry_every: u16::MAX,
        smid_sample_every: u16::MAX,
        smid_update_every: u16::MAX,
        smid_budget: u16::MAX,
        report_fraction: 1.0,
        alpha_lo: 1.0,
        alpha_hi: 1.0,
        alpha_rate_max: 1.0,
        lambda: values([1.0; 3]),
        eta: values([1.0; 3]),
        disturbance: values([1.0; 3]),
        noise: values([1.0; 3]),
        y_max: values([1.0; 3]),
        ydot_max: values([1.0; 3]),
        accel_max: values([1.0; 3]),
        prior_lo: values([1.0; 4]),
        prior_hi: values([1.0; 4]),
        theta_lo: values([1.0; 4]),
        theta_hi: values([1.0; 4]),
        smid_updates: u32::MAX,
    });
    assert!(encode(u16::MAX, &report).len() < f.len());
}
