//! The wire between host and node (DESIGN "The wire"; byte-level specification in
//! `docs/wire-format.md`, pinned by golden-byte tests).
//!
//! A **frame** is
//!
//! ```text
//! COBS( version:u8 | seq:u16 LE | postcard(Message) | crc32:u32 LE ) 0x00
//! ```
//!
//! with the CRC-32/ISO-HDLC (the zlib/Ethernet CRC) over every byte before it. COBS removes
//! every `0x00` from the frame body, so `0x00` only ever delimits: a receiver that sees
//! garbage resynchronises at the next delimiter. [`FrameReceiver`] has a fixed buffer,
//! never panics, and counts every rejected frame by cause ([`RxStats`]).
//!
//! Messages carry `f32` (the microcontroller's precision) in `heapless` vectors whose length
//! is on the wire, so one message set serves every model (`m ≤ 3` outputs, `p ≤ 4`
//! parameters); the node checks the lengths against its model. Times are `u32`
//! microseconds of the plant clock.

use heapless::Vec;
use serde::{Deserialize, Serialize};

/// Protocol version carried in every frame; a frame with another version is rejected.
/// Version 2: strict channels, honest repeats, the configuration query, the longer
/// [`FaultCounters`].
pub const PROTOCOL_VERSION: u8 = 3;
/// Largest number of outputs a message carries.
pub const MAX_OUTPUTS: usize = 3;
/// Largest number of parameters a message carries.
pub const MAX_PARAMS: usize = 4;
/// Knots in one [`PlanSegment`].
pub const KNOTS_PER_SEGMENT: usize = 8;
/// Largest serialised message (postcard bytes); every message fits (a unit test checks the
/// largest one).
pub const MAX_MESSAGE: usize = 384;
/// Largest frame body before COBS: version, sequence number, message, CRC.
pub const MAX_RAW_FRAME: usize = 1 + 2 + MAX_MESSAGE + 4;
/// Largest encoded frame on the wire, delimiter included (COBS adds one byte per 254).
pub const MAX_FRAME: usize = MAX_RAW_FRAME + MAX_RAW_FRAME / 254 + 2;
/// Smallest frame body: version, sequence number, a one-byte message, CRC.
pub const MIN_RAW_FRAME: usize = 1 + 2 + 1 + 4;

/// Per-output values (`m` entries).
pub type Outputs = Vec<f32, MAX_OUTPUTS>;
/// Per-parameter values (`p` entries).
pub type Params = Vec<f32, MAX_PARAMS>;

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// CRC-32/ISO-HDLC of `bytes` (poly `0x04C11DB7` reflected, init and xorout `0xFFFFFFFF`;
/// `crc32(b"123456789") = 0xCBF43926`).
pub fn crc32(bytes: &[u8]) -> u32 {
    CRC.checksum(bytes)
}

/// The model structure a node runs (its regressor and outputs are compiled in). A node
/// takes a host's [`Hello`] only when its kind, model id, output count and parameter count
/// equal the node's own (else `Nack ModelMismatch`).
///
/// A user's model is `User`, told apart by the `model_id` the user chooses ([`Hello`],
/// [`ConfigReport`]). The id is a field of its own, not a payload of this enum, and the two
/// messages that carry it are decoded out of line (`out_of_line`): with a `User(id)`
/// payload, or with `User` and the id decoded inline, the node's Measurement decoding was
/// ≈ 500 instructions longer on the Cortex-M4F (`frame_decode_measurement` 4,106 → 4,606,
/// the drag node's command latency 10,200 > its 10,000 target); decoded out of line it is
/// 3,880 (`harness measure-firmware`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ModelKind {
    /// Double integrator with quadratic drag (thesis 4.1), `m = 3`, `p = 1`.
    Drag3d,
    /// Wing rock (thesis 4.5), `m = 1`, `p = 4`.
    WingRock,
    /// A model of the user's own (`docs/your-own-system.md`): any `m`, `p` within the caps,
    /// identified by its `model_id`.
    User,
}

impl ModelKind {
    /// The output and parameter counts `(m, p)` of a shipped model (`None` for `User`).
    pub fn dimensions(self) -> Option<(usize, usize)> {
        match self {
            Self::Drag3d => Some((3, 1)),
            Self::WingRock => Some((1, 4)),
            Self::User => None,
        }
    }
}

/// Version and capability exchange; the host sends it first, the node answers with its own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    /// Model structure.
    pub model: ModelKind,
    /// The user's id of a `User` model (0 for the shipped models).
    pub model_id: u16,
    /// Outputs `m`.
    pub outputs: u8,
    /// Parameters `p`.
    pub params: u8,
    /// Plan segments the node can buffer (0 in the host's Hello).
    pub segment_capacity: u8,
    /// Control period (µs).
    pub control_period_us: u32,
}

/// One knot of a plan: the reference state and the bandwidth at `t0 + k·dt`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Knot {
    /// `y*`.
    pub y: Outputs,
    /// `ẏ*`.
    pub ydot: Outputs,
    /// `α`.
    pub alpha: Outputs,
}

/// A piece of a plan: knots at `t0_us + k·dt_us`. Between knots the node interpolates the
/// reference by the cubic Hermite polynomial through `(y*, ẏ*)` at both ends (exactly the
/// planner's C² spline, whose acceleration is linear between knots) and `α` linearly.
/// Consecutive segments of a plan share their boundary knot (bit-identical).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanSegment {
    /// Plan identifier (the [`ModelUpdate`] with the same id carries its model).
    pub plan: u16,
    /// Index of this segment within its plan (0, 1, …).
    pub index: u16,
    /// `true` on the plan's final segment.
    pub last: bool,
    /// Time of the first knot (µs).
    pub t0_us: u32,
    /// Knot spacing (µs, > 0).
    pub dt_us: u32,
    /// At least two knots.
    pub knots: Vec<Knot, KNOTS_PER_SEGMENT>,
}

/// The model a plan was computed with (SPEC §7): the parameter box `Θ` (so `θ̂`, `θ̃`) and
/// the initial tube `Φ0`, `Ω0`. The node switches plan and model together.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelUpdate {
    /// Plan identifier.
    pub plan: u16,
    /// `θ_lo`.
    pub theta_lo: Params,
    /// `θ_hi`.
    pub theta_hi: Params,
    /// `Φ0` at the plan's first knot.
    pub phi0: Outputs,
    /// `Ω0` at the plan's first knot.
    pub omega0: Outputs,
}

/// A sensor sample (plant → node).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// Sample time (µs).
    pub t_us: u32,
    /// `y`.
    pub y: Outputs,
    /// `ẏ`.
    pub ydot: Outputs,
    /// Measured `ÿ` (accelerometer, `|noise| ≤ N`).
    pub accel: Outputs,
}

/// What the node is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum NodeMode {
    /// No plan yet: commands zero.
    Idle,
    /// Tracking a buffered plan.
    Tracking,
    /// The buffer ran out (link loss or the plan's end): holding the last reference.
    Holding,
}

/// The command for the sample just received (node → plant).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Time of the measurement it answers (µs).
    pub t_us: u32,
    /// `u`.
    pub u: Outputs,
    /// Mode.
    pub mode: NodeMode,
}

/// Fault counters of the node (monotone, saturating).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaultCounters {
    /// Measurements rejected (non-finite, implausible, time not increasing, wrong length).
    pub measurements_rejected: u32,
    /// Control periods in which some output was outside its tube.
    pub tube_exits: u32,
    /// SMID updates that proved the window inconsistent with `D`, `N` (box kept).
    pub smid_inconsistent: u32,
    /// Final refusals of a ModelUpdate or PlanSegment, and plans dropped at their switch
    /// (each answered by a [`Nack`] whose reason is not transient).
    pub plans_rejected: u32,
    /// Transient Nacks (`UnknownPlan`, `OutOfOrder`, `BufferFull`: resend later).
    pub transient_nacks: u32,
    /// Frames the node's two receivers dropped (all causes of [`RxStats`]).
    pub frames_rejected: u32,
    /// Frames on the bus that are not a Measurement (dropped, no reply, no state change).
    pub bus_frames_refused: u32,
    /// Host-link frames refused: a Measurement, a message the node never takes, a Hello for
    /// another model (each Nacked, no state change).
    pub host_frames_refused: u32,
    /// Control periods spent holding the last reference.
    pub holding_periods: u32,
    /// SMID samples dropped because the queue waiting for a running update was full.
    pub smid_samples_dropped: u32,
    /// Control periods whose tube step needed the held-command excess (an aggressive plan:
    /// the tube grew to stay sound).
    pub held_excess_periods: u32,
    /// Replies dropped because the outbox was full (zero by construction; counted if not).
    pub messages_dropped: u32,
    /// Control periods of a flown plan without a certified tube: the period that lost the
    /// certificate (a rejected measurement, a refused controller or tube step) and every one
    /// after it until the next plan starts.
    pub uncertified_periods: u32,
}

/// Periodic state report (node → host).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Time (µs).
    pub t_us: u32,
    /// Active plan (`u16::MAX` when none).
    pub plan: u16,
    /// Sliding variable `s`.
    pub s: Outputs,
    /// `Φ`.
    pub phi: Outputs,
    /// `Ω`.
    pub omega: Outputs,
    /// Bit `i` set: output `i` has `|s| ≤ Φ` and `|ỹ| ≤ Ω`.
    pub in_tube: u8,
    /// Plan segments buffered.
    pub buffered: u8,
    /// Fault counters.
    pub faults: FaultCounters,
}

/// The SMID box, sent when it has shrunk enough (node → host).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParameterBounds {
    /// Time of the update (µs).
    pub t_us: u32,
    /// `θ_lo`.
    pub theta_lo: Params,
    /// `θ_hi`.
    pub theta_hi: Params,
    /// SMID updates so far.
    pub updates: u32,
}

/// Positive acknowledgement of the frame with sequence number `seq`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ack {
    /// The acknowledged frame.
    pub seq: u16,
}

/// Why the node refused a plan segment or model update.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum NackReason {
    /// A vector has the wrong length for the node's model, or a segment has < 2 knots.
    WrongDimensions,
    /// A value is NaN/±∞, a box is inverted, `Φ0 ≤ 0`, `Ω0 < 0` or `dt = 0`.
    InvalidValue,
    /// A bandwidth is outside `[α_lo, α_hi]` or changes faster than `v_max`.
    BandwidthOutOfRange,
    /// A segment for a plan whose [`ModelUpdate`] the node does not hold.
    UnknownPlan,
    /// Not the next segment of its plan, or not starting at the previous one's last knot.
    OutOfOrder,
    /// The segment buffer is full (retry later).
    BufferFull,
    /// The plan starts before the node's current time.
    Stale,
    /// At the switch, `|s| > Φ0` or `|ỹ| > Ω0` on some output (plan dropped).
    TubeCheckFailed,
    /// The plan's box does not contain the node's identified box (plan dropped).
    ModelExcludesIdentifiedSet,
    /// The message is one the node does not accept (e.g. a Command).
    Unexpected,
    /// A Measurement on the host link (measurements belong to the bus).
    WrongChannel,
    /// A repeat of a ModelUpdate or PlanSegment the node holds, with different content.
    ConflictingRepeat,
    /// A segment of the plan in flight that was already flown (the node cannot compare it).
    AlreadyFlown,
    /// A segment after the one marked `last`.
    PastLastSegment,
    /// A Hello announcing another model, or other output or parameter counts.
    ModelMismatch,
}

impl NackReason {
    /// `true` for the reasons that invite a resend later (`UnknownPlan`, `OutOfOrder`,
    /// `BufferFull`); every other reason is final.
    pub fn is_transient(self) -> bool {
        matches!(
            self,
            NackReason::UnknownPlan | NackReason::OutOfOrder | NackReason::BufferFull
        )
    }
}

/// Negative acknowledgement of the frame with sequence number `seq`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Nack {
    /// The refused frame.
    pub seq: u16,
    /// Why.
    pub reason: NackReason,
}

/// Asynchronous fault kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum FaultCode {
    /// A measurement was rejected (the previous command is repeated).
    MeasurementRejected,
    /// Some output left its tube.
    TubeExit,
    /// SMID proved its window inconsistent (box kept).
    SmidInconsistent,
    /// No host frame for longer than the link timeout.
    LinkLost,
    /// The buffered plan ran out: holding the last reference.
    PlanExhausted,
    /// The controller or tube step refused its input (the previous command is repeated).
    ControllerError,
    /// A period of the flown plan went without its sound tube step: the tube is no longer a
    /// certified bound until the next plan starts (sent once per loss).
    TubeUncertified,
}

/// An asynchronous fault report (node → host).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fault {
    /// Time (µs).
    pub t_us: u32,
    /// What happened.
    pub code: FaultCode,
}

/// The host asks for the node's configuration (answered by a [`ConfigReport`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConfigRequest;

/// The node's configuration and identification state, as it runs (node → host).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConfigReport {
    /// Model structure.
    pub model: ModelKind,
    /// The user's id of a `User` model (0 for the shipped models).
    pub model_id: u16,
    /// Outputs `m`.
    pub outputs: u8,
    /// Parameters `p`.
    pub params: u8,
    /// Plan segments the node can buffer.
    pub segment_capacity: u8,
    /// Control period (µs).
    pub control_period_us: u32,
    /// LinkLost after this long without a host frame (µs).
    pub link_timeout_us: u32,
    /// Telemetry every this many control periods (0: never).
    pub telemetry_every: u16,
    /// SMID samples every this many control periods (0: no SMID).
    pub smid_sample_every: u16,
    /// SMID updates every this many samples.
    pub smid_update_every: u16,
    /// Units of SMID update work per control period.
    pub smid_budget: u16,
    /// ParameterBounds when a width has dropped to `1 − f` of its last reported value.
    pub report_fraction: f32,
    /// `α_lo`.
    pub alpha_lo: f32,
    /// `α_hi`.
    pub alpha_hi: f32,
    /// `v_max` of `α`.
    pub alpha_rate_max: f32,
    /// `λ`.
    pub lambda: Outputs,
    /// `η`.
    pub eta: Outputs,
    /// Disturbance bound `D`.
    pub disturbance: Outputs,
    /// Accelerometer noise bound `N`.
    pub noise: Outputs,
    /// Plausibility limit of `|y|`.
    pub y_max: Outputs,
    /// Plausibility limit of `|ẏ|`.
    pub ydot_max: Outputs,
    /// Plausibility limit of `|a|`.
    pub accel_max: Outputs,
    /// The prior box `Θ⁰`.
    pub prior_lo: Params,
    /// See `prior_lo`.
    pub prior_hi: Params,
    /// The identified box now.
    pub theta_lo: Params,
    /// See `theta_lo`.
    pub theta_hi: Params,
    /// SMID updates so far.
    pub smid_updates: u32,
}

/// Every message on the wire; the postcard tag is the variant's position (0 = Hello).
// No heap to box the large variant in: a Message is a fixed-size value (about 300 bytes).
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// 0: version and capabilities.
    #[serde(deserialize_with = "out_of_line")]
    Hello(Hello),
    /// 1: a piece of a plan.
    PlanSegment(PlanSegment),
    /// 2: the model of a plan.
    ModelUpdate(ModelUpdate),
    /// 3: a sensor sample.
    Measurement(Measurement),
    /// 4: a command.
    Command(Command),
    /// 5: state report.
    Telemetry(Telemetry),
    /// 6: SMID box.
    ParameterBounds(ParameterBounds),
    /// 7: positive acknowledgement.
    Ack(Ack),
    /// 8: negative acknowledgement.
    Nack(Nack),
    /// 9: fault report.
    Fault(Fault),
    /// 10: configuration query.
    ConfigRequest(ConfigRequest),
    /// 11: configuration report.
    #[serde(deserialize_with = "out_of_line")]
    ConfigReport(ConfigReport),
}

/// Decodes a rare message in a function of its own, so that its fields do not weigh on the
/// code of the per-period ones (Measurement) the compiler lays out together with them.
#[inline(never)]
fn out_of_line<'de, D: serde::Deserializer<'de>, V: Deserialize<'de>>(d: D) -> Result<V, D::Error> {
    V::deserialize(d)
}

/// Number of message tags (`0..MESSAGE_TAGS`).
pub const MESSAGE_TAGS: u8 = 12;

/// A decoded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Sender's sequence number.
    pub seq: u16,
    /// The message.
    pub message: Message,
}

/// Why a frame could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// The message does not fit [`MAX_MESSAGE`] bytes, or the output buffer is too small.
    TooLarge,
}

/// Encodes `message` with sequence number `seq` into `out` (at least [`MAX_FRAME`] bytes
/// suffice); returns the number of bytes written, delimiter included.
pub fn encode_frame(seq: u16, message: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut raw = [0u8; MAX_RAW_FRAME];
    let [lo, hi] = seq.to_le_bytes();
    let (head, body) = raw.split_at_mut(3);
    for (slot, b) in head.iter_mut().zip([PROTOCOL_VERSION, lo, hi]) {
        *slot = b;
    }
    let n = postcard::to_slice(message, body)
        .map_err(|_| EncodeError::TooLarge)?
        .len();
    let end = 3 + n;
    let crc = crc32(raw.get(..end).ok_or(EncodeError::TooLarge)?);
    let tail = raw.get_mut(end..end + 4).ok_or(EncodeError::TooLarge)?;
    for (slot, b) in tail.iter_mut().zip(crc.to_le_bytes()) {
        *slot = b;
    }
    let src = raw.get(..end + 4).ok_or(EncodeError::TooLarge)?;
    let len = cobs::try_encode(src, out).map_err(|_| EncodeError::TooLarge)?;
    *out.get_mut(len).ok_or(EncodeError::TooLarge)? = 0;
    Ok(len + 1)
}

/// Why a received frame was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// More bytes than the receiver's buffer before a delimiter (the rest is skipped).
    Overflow,
    /// The bytes between two delimiters are not valid COBS.
    Cobs,
    /// Decoded body shorter than [`MIN_RAW_FRAME`].
    Length,
    /// CRC mismatch.
    Crc,
    /// Protocol version other than [`PROTOCOL_VERSION`].
    Version,
    /// Message tag `≥` [`MESSAGE_TAGS`].
    UnknownTag,
    /// CRC and tag are right but the message does not decode (or has trailing bytes).
    Malformed,
}

/// Rejected frames by cause, and accepted frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RxStats {
    /// Frames accepted.
    pub accepted: u32,
    /// [`FrameError::Overflow`].
    pub overflow: u32,
    /// [`FrameError::Cobs`].
    pub cobs: u32,
    /// [`FrameError::Length`].
    pub length: u32,
    /// [`FrameError::Crc`].
    pub crc: u32,
    /// [`FrameError::Version`].
    pub version: u32,
    /// [`FrameError::UnknownTag`].
    pub unknown_tag: u32,
    /// [`FrameError::Malformed`].
    pub malformed: u32,
}

impl RxStats {
    /// All rejected frames.
    pub fn rejected(&self) -> u32 {
        self.overflow
            .saturating_add(self.cobs)
            .saturating_add(self.length)
            .saturating_add(self.crc)
            .saturating_add(self.version)
            .saturating_add(self.unknown_tag)
            .saturating_add(self.malformed)
    }
    fn count(&mut self, e: FrameError) {
        let c = match e {
            FrameError::Overflow => &mut self.overflow,
            FrameError::Cobs => &mut self.cobs,
            FrameError::Length => &mut self.length,
            FrameError::Crc => &mut self.crc,
            FrameError::Version => &mut self.version,
            FrameError::UnknownTag => &mut self.unknown_tag,
            FrameError::Malformed => &mut self.malformed,
        };
        *c = c.saturating_add(1);
    }
}

/// COBS-decodes `buf` in place and returns the decoded length (`None` for an invalid
/// encoding: a zero byte, or a code byte pointing past the end).
///
/// Written here rather than taken from the `cobs` crate (which does the encoding): that
/// crate's decoder indexes slices with bounds checks the optimiser cannot remove, which
/// would leave the panic machinery linked into the firmware image; this one only uses
/// `get`, so the image provably contains no panic path (`harness measure-firmware`).
pub fn cobs_decode_in_place(buf: &mut [u8]) -> Option<usize> {
    let end = buf.len();
    let (mut src, mut dst) = (0usize, 0usize);
    while src < end {
        let code = usize::from(*buf.get(src)?);
        if code == 0 || src + code > end {
            return None;
        }
        src += 1;
        for _ in 1..code {
            let b = *buf.get(src)?;
            *buf.get_mut(dst)? = b;
            src += 1;
            dst += 1;
        }
        if code != 0xFF && src < end {
            *buf.get_mut(dst)? = 0;
            dst += 1;
        }
    }
    Some(dst)
}

/// Decodes one frame body (the bytes between delimiters, COBS-encoded) in place.
pub fn decode_frame(encoded: &mut [u8]) -> Result<Frame, FrameError> {
    let n = cobs_decode_in_place(encoded).ok_or(FrameError::Cobs)?;
    let raw = encoded.get(..n).ok_or(FrameError::Cobs)?;
    if n < MIN_RAW_FRAME {
        return Err(FrameError::Length);
    }
    let (body, crc) = raw.split_at_checked(n - 4).ok_or(FrameError::Length)?;
    let crc: [u8; 4] = crc.try_into().map_err(|_| FrameError::Length)?;
    if crc32(body) != u32::from_le_bytes(crc) {
        return Err(FrameError::Crc);
    }
    let (&version, rest) = body.split_first().ok_or(FrameError::Length)?;
    if version != PROTOCOL_VERSION {
        return Err(FrameError::Version);
    }
    let (seq, msg) = rest.split_at_checked(2).ok_or(FrameError::Length)?;
    let seq = u16::from_le_bytes(seq.try_into().map_err(|_| FrameError::Length)?);
    if msg.first().is_none_or(|&tag| tag >= MESSAGE_TAGS) {
        return Err(FrameError::UnknownTag);
    }
    match postcard::take_from_bytes::<Message>(msg) {
        Ok((message, [])) => Ok(Frame { seq, message }),
        _ => Err(FrameError::Malformed),
    }
}

/// A byte-at-a-time frame receiver with an `N`-byte buffer (`N ≥` [`MAX_FRAME`] for the
/// largest message). Garbage is dropped up to the next `0x00`; an empty frame (two
/// delimiters in a row) is ignored without counting, so a sender may flush with `0x00`.
#[derive(Clone, Debug)]
pub struct FrameReceiver<const N: usize> {
    buf: [u8; N],
    len: usize,
    overflowed: bool,
    stats: RxStats,
}

impl<const N: usize> Default for FrameReceiver<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> FrameReceiver<N> {
    /// An empty receiver.
    pub const fn new() -> Self {
        Self {
            buf: [0; N],
            len: 0,
            overflowed: false,
            stats: RxStats {
                accepted: 0,
                overflow: 0,
                cobs: 0,
                length: 0,
                crc: 0,
                version: 0,
                unknown_tag: 0,
                malformed: 0,
            },
        }
    }
    /// Counters so far.
    pub fn stats(&self) -> &RxStats {
        &self.stats
    }
    /// Takes one byte; at a delimiter returns the frame or the reason it was dropped.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, FrameError>> {
        if byte != 0 {
            match self.buf.get_mut(self.len) {
                Some(slot) if !self.overflowed => {
                    *slot = byte;
                    self.len += 1;
                }
                _ => self.overflowed = true,
            }
            return None;
        }
        let (len, overflowed) = (self.len, self.overflowed);
        self.len = 0;
        self.overflowed = false;
        let result = if overflowed {
            Err(FrameError::Overflow)
        } else if len == 0 {
            return None;
        } else {
            match self.buf.get_mut(..len) {
                Some(body) => decode_frame(body),
                None => Err(FrameError::Overflow),
            }
        };
        match &result {
            Ok(_) => self.stats.accepted = self.stats.accepted.saturating_add(1),
            Err(e) => self.stats.count(*e),
        }
        Some(result)
    }
    /// Feeds a chunk of bytes, calling `on_frame` for every delimiter that ends a frame.
    pub fn feed(&mut self, bytes: &[u8], mut on_frame: impl FnMut(Result<Frame, FrameError>)) {
        for &b in bytes {
            if let Some(r) = self.push(b) {
                on_frame(r);
            }
        }
    }
}

/// `Outputs`/`Params` from a slice (extra entries beyond the capacity are dropped).
pub fn values<const N: usize>(v: impl IntoIterator<Item = f32>) -> Vec<f32, N> {
    let mut out = Vec::new();
    for x in v {
        if out.push(x).is_err() {
            break;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn segment() -> Message {
        let knot = Knot {
            y: values((0..MAX_OUTPUTS).map(|i| i as f32)),
            ydot: values((0..MAX_OUTPUTS).map(|i| 1.0 + i as f32)),
            alpha: values((0..MAX_OUTPUTS).map(|i| 2.0 + i as f32)),
        };
        let mut knots = Vec::new();
        for _ in 0..KNOTS_PER_SEGMENT {
            knots.push(knot.clone()).unwrap();
        }
        Message::PlanSegment(PlanSegment {
            plan: u16::MAX,
            index: u16::MAX,
            last: true,
            t0_us: u32::MAX,
            dt_us: u32::MAX,
            knots,
        })
    }

    #[test]
    fn crc_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    fn encoded_len(msg: &Message) -> usize {
        let mut scratch = [0u8; 4096];
        postcard::to_slice(msg, &mut scratch).unwrap().len()
    }

    /// `docs/wire-format.md`, "Raising the caps": at the caps `m = MAX_OUTPUTS`,
    /// `p = MAX_PARAMS`, with every integer at its longest varint, a PlanSegment is
    /// `43 + 96 m` bytes and a ConfigReport `62 + 28 m + 16 p`, and every message fits
    /// [`MAX_MESSAGE`].
    #[test]
    fn every_message_at_the_caps_fits_and_the_documented_sizes_hold() {
        let (m, p) = (MAX_OUTPUTS, MAX_PARAMS);
        let outs = || values((0..m).map(|i| i as f32));
        let pars = || values((0..p).map(|i| i as f32));
        let seg = segment();
        assert_eq!(encoded_len(&seg), 43 + 96 * m);
        let report = Message::ConfigReport(ConfigReport {
            model: ModelKind::User,
            model_id: u16::MAX,
            outputs: u8::MAX,
            params: u8::MAX,
            segment_capacity: u8::MAX,
            control_period_us: u32::MAX,
            link_timeout_us: u32::MAX,
            telemetry_every: u16::MAX,
            smid_sample_every: u16::MAX,
            smid_update_every: u16::MAX,
            smid_budget: u16::MAX,
            report_fraction: 0.3,
            alpha_lo: 1.0,
            alpha_hi: 2.0,
            alpha_rate_max: 3.0,
            lambda: outs(),
            eta: outs(),
            disturbance: outs(),
            noise: outs(),
            y_max: outs(),
            ydot_max: outs(),
            accel_max: outs(),
            prior_lo: pars(),
            prior_hi: pars(),
            theta_lo: pars(),
            theta_hi: pars(),
            smid_updates: u32::MAX,
        });
        assert_eq!(encoded_len(&report), 62 + 28 * m + 16 * p);
        let update = Message::ModelUpdate(ModelUpdate {
            plan: u16::MAX,
            theta_lo: pars(),
            theta_hi: pars(),
            phi0: outs(),
            omega0: outs(),
        });
        let hello = Message::Hello(Hello {
            model: ModelKind::User,
            model_id: u16::MAX,
            outputs: u8::MAX,
            params: u8::MAX,
            segment_capacity: u8::MAX,
            control_period_us: u32::MAX,
        });
        for msg in [seg, report, update, hello] {
            assert!(encoded_len(&msg) <= MAX_MESSAGE, "{msg:?}");
        }
    }

    #[test]
    fn the_largest_message_fits_and_round_trips() {
        let msg = segment();
        let mut scratch = [0u8; 1024];
        let n = postcard::to_slice(&msg, &mut scratch).unwrap().len();
        assert!(n <= MAX_MESSAGE, "{n} > {MAX_MESSAGE}");
        let mut out = [0u8; MAX_FRAME];
        let len = encode_frame(7, &msg, &mut out).unwrap();
        assert!(out[..len - 1].iter().all(|&b| b != 0));
        let mut rx = FrameReceiver::<MAX_FRAME>::new();
        let mut got = None;
        rx.feed(&out[..len], |r| got = Some(r));
        assert_eq!(
            got,
            Some(Ok(Frame {
                seq: 7,
                message: msg
            }))
        );
    }

    #[test]
    fn receiver_resynchronises_after_garbage_and_counts_causes() {
        let msg = Message::Ack(Ack { seq: 3 });
        let mut f = [0u8; MAX_FRAME];
        let n = encode_frame(1, &msg, &mut f).unwrap();
        let mut rx = FrameReceiver::<MAX_FRAME>::new();
        let mut ok = 0;
        rx.feed(&[0x55, 0x12, 0x00], |_| {});
        rx.feed(&f[..n], |r| ok += usize::from(r.is_ok()));
        // A too-long run of garbage overflows and is skipped up to the delimiter.
        rx.feed(&[0xAA; 2 * MAX_FRAME], |_| {});
        rx.feed(&[0x00], |_| {});
        rx.feed(&f[..n], |r| ok += usize::from(r.is_ok()));
        assert_eq!(ok, 2);
        let s = rx.stats();
        assert_eq!((s.accepted, s.overflow, s.rejected()), (2, 1, 2));
    }
}
