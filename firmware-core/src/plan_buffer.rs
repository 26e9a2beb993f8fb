//! The streamed plan on the node: a bounded buffer of validated plan segments and the
//! reference they define (DESIGN "The node"; wire form [`crate::protocol::PlanSegment`]).
//!
//! Between knots `t_k`, `t_{k+1} = t_k + Δ` the reference is the cubic Hermite polynomial
//! through `(y*_k, ẏ*_k)` and `(y*_{k+1}, ẏ*_{k+1})` (with `τ = (t − t_k)/Δ`):
//!
//! ```text
//! y*(t) = h00(τ) y_k + h10(τ) Δ ẏ_k + h01(τ) y_{k+1} + h11(τ) Δ ẏ_{k+1}
//! h00 = 2τ³ − 3τ² + 1,  h10 = τ³ − 2τ² + τ,  h01 = −2τ³ + 3τ²,  h11 = τ³ − τ²
//! ```
//!
//! so `y*`, `ẏ*` are continuous whatever the data (the tube needs that: a jump in `y*`
//! would jump `ỹ`), `ÿ*` is linear on each interval and the jerk is the constant
//! `(12(y_k − y_{k+1}) + 6Δ(ẏ_k + ẏ_{k+1}))/Δ³`. For the planner's C² spline (acceleration
//! linear between knots) this is the spline itself. `α` is linear between knots.
//!
//! [`PlanBuffer::bounds_over`] gives the sound magnitude box of SPEC §3 over a control
//! step: the step is split at knots and [`ReferenceBounds::over_step`] is applied to each
//! piece with that interval's exact jerk (`ÿ*` may jump at a knot; each piece uses its own
//! one-sided values), and the pieces' boxes are joined.

use crate::model::OutputState;
use crate::protocol::{PlanSegment, KNOTS_PER_SEGMENT};
use crate::reference::{Reference, ReferenceBounds};
use crate::tube::BandwidthLimits;
use crate::Real;
use heapless::{Deque, Vec};
use nalgebra::SVector;

/// Why a segment was not stored (mapped to a [`crate::protocol::NackReason`] by the node).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SegmentError {
    /// Wrong vector length, fewer than two knots, `dt = 0` or an end time past `u32::MAX`.
    WrongDimensions,
    /// A non-finite value.
    InvalidValue,
    /// `α` outside its limits or changing faster than `v_max`.
    BandwidthOutOfRange,
    /// Not the successor of the plan's last stored segment.
    OutOfOrder,
    /// The buffer is full.
    BufferFull,
}

/// One knot in the working precision.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StoredKnot<T: Real, const M: usize> {
    /// `y*`.
    pub y: SVector<T, M>,
    /// `ẏ*`.
    pub ydot: SVector<T, M>,
    /// `α`.
    pub alpha: SVector<T, M>,
}

/// A validated segment.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment<T: Real, const M: usize> {
    /// Plan identifier.
    pub plan: u16,
    /// Index within the plan.
    pub index: u16,
    /// Final segment of its plan.
    pub last: bool,
    /// First knot time (µs).
    pub t0_us: u32,
    /// Knot spacing (µs).
    pub dt_us: u32,
    /// Knots (≥ 2).
    pub knots: Vec<StoredKnot<T, M>, KNOTS_PER_SEGMENT>,
}

fn vector<T: Real, const M: usize>(v: &[f32]) -> Result<SVector<T, M>, SegmentError> {
    if v.len() != M {
        return Err(SegmentError::WrongDimensions);
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(SegmentError::InvalidValue);
    }
    Ok(SVector::from_iterator(
        v.iter().map(|&x| T::lit(f64::from(x))),
    ))
}

impl<T: Real, const M: usize> Segment<T, M> {
    /// Validates a wire segment: dimensions, finiteness, `α` within `limits` at every knot
    /// and within its rate limit between knots.
    pub fn from_wire(seg: &PlanSegment, limits: &BandwidthLimits<T>) -> Result<Self, SegmentError> {
        if seg.knots.len() < 2 || seg.dt_us == 0 {
            return Err(SegmentError::WrongDimensions);
        }
        let mut knots = Vec::new();
        for k in &seg.knots {
            let knot = StoredKnot {
                y: vector(&k.y)?,
                ydot: vector(&k.ydot)?,
                alpha: vector(&k.alpha)?,
            };
            knots
                .push(knot)
                .map_err(|_| SegmentError::WrongDimensions)?;
        }
        let out = Self {
            plan: seg.plan,
            index: seg.index,
            last: seg.last,
            t0_us: seg.t0_us,
            dt_us: seg.dt_us,
            knots,
        };
        out.end_us().ok_or(SegmentError::WrongDimensions)?;
        let h = T::lit(f64::from(seg.dt_us) * 1e-6);
        for pair in out.knots.windows(2) {
            if let [a, b] = pair {
                limits
                    .check_step(&a.alpha, &b.alpha, h)
                    .map_err(|_| SegmentError::BandwidthOutOfRange)?;
            }
        }
        Ok(out)
    }
    /// Time of the last knot (µs); `None` on overflow.
    pub fn end_us(&self) -> Option<u32> {
        let n = u32::try_from(self.knots.len().saturating_sub(1)).ok()?;
        self.dt_us.checked_mul(n)?.checked_add(self.t0_us)
    }
    /// The first knot.
    pub fn first(&self) -> Option<&StoredKnot<T, M>> {
        self.knots.first()
    }
    /// The last knot.
    pub fn last_knot(&self) -> Option<&StoredKnot<T, M>> {
        self.knots.last()
    }
    /// Whether `t` lies in `[t0, end]`.
    pub fn covers(&self, t_us: u32) -> bool {
        self.end_us()
            .is_some_and(|end| t_us >= self.t0_us && t_us <= end)
    }
    /// Interval index and `τ ∈ [0, 1]` of `t` (clamped into the segment).
    fn locate(&self, t_us: u32) -> (usize, T) {
        let rel = t_us.saturating_sub(self.t0_us);
        let intervals = self.knots.len().saturating_sub(1).max(1);
        let k = usize::try_from(rel / self.dt_us.max(1))
            .unwrap_or(usize::MAX)
            .min(intervals - 1);
        let k_start = self
            .dt_us
            .saturating_mul(u32::try_from(k).unwrap_or(u32::MAX));
        let tau = T::lit(f64::from(rel.saturating_sub(k_start))) / T::lit(f64::from(self.dt_us));
        (k, tau.min(T::one()))
    }
    /// Reference, `α` and jerk on interval `k` at `τ ∈ [0, 1]`.
    fn eval(&self, k: usize, tau: T) -> Option<(Reference<T, M>, SVector<T, M>, SVector<T, M>)> {
        let a = self.knots.get(k)?;
        let b = self.knots.get(k + 1)?;
        let dt = T::lit(f64::from(self.dt_us) * 1e-6);
        let (t2, t3) = (tau * tau, tau * tau * tau);
        let l = T::lit;
        let h = [
            l(2.0) * t3 - l(3.0) * t2 + T::one(),
            t3 - l(2.0) * t2 + tau,
            l(3.0) * t2 - l(2.0) * t3,
            t3 - t2,
        ];
        let d = [
            l(6.0) * t2 - l(6.0) * tau,
            l(3.0) * t2 - l(4.0) * tau + T::one(),
            l(6.0) * tau - l(6.0) * t2,
            l(3.0) * t2 - l(2.0) * tau,
        ];
        let dd = [
            l(12.0) * tau - l(6.0),
            l(6.0) * tau - l(4.0),
            l(6.0) - l(12.0) * tau,
            l(6.0) * tau - l(2.0),
        ];
        let (va, vb) = (a.ydot * dt, b.ydot * dt);
        let comb = |c: &[T; 4]| a.y * c[0] + va * c[1] + b.y * c[2] + vb * c[3];
        let y = comb(&h);
        let ydot = comb(&d) / dt;
        let yddot = comb(&dd) / (dt * dt);
        let jerk = ((a.y - b.y) * l(12.0) + (va + vb) * l(6.0)) / (dt * dt * dt);
        let alpha = a.alpha + (b.alpha - a.alpha) * tau;
        Some((Reference::new(y, ydot, yddot), alpha, jerk))
    }
    /// The reference and bandwidth at `t` (clamped into the segment).
    pub fn sample(&self, t_us: u32) -> Option<(Reference<T, M>, SVector<T, M>)> {
        let (k, tau) = self.locate(t_us);
        self.eval(k, tau).map(|(r, a, _)| (r, a))
    }
    /// Bounds of the reference over `[a, b] ⊆` this segment, and the least `α` there; the
    /// acceleration's change is measured from `base` (`ÿ*` at the start of the step; `ÿ*` is
    /// linear on each interval, so its endpoints give the change exactly).
    fn bounds_within(
        &self,
        a_us: u32,
        b_us: u32,
        base: &SVector<T, M>,
    ) -> Option<(ReferenceBounds<T, M>, SVector<T, M>)> {
        let mut acc: Option<(ReferenceBounds<T, M>, SVector<T, M>)> = None;
        let mut t = a_us;
        loop {
            let (k, tau0) = self.locate(t);
            let k_end = self
                .t0_us
                .checked_add(self.dt_us.checked_mul(u32::try_from(k + 1).ok()?)?)?;
            let piece_end = b_us.min(k_end);
            let tau1 = T::lit(f64::from(piece_end.saturating_sub(k_end - self.dt_us)))
                / T::lit(f64::from(self.dt_us));
            let (r0, al0, jerk) = self.eval(k, tau0)?;
            let (r1, al1, _) = self.eval(k, tau1.min(T::one()))?;
            let h = T::lit(f64::from(piece_end.saturating_sub(t)) * 1e-6);
            let mut b = ReferenceBounds::over_step(&r0, &r1, h, &jerk.abs()).ok()?;
            b.yddot_change = (r0.yddot - base).abs().sup(&(r1.yddot - base).abs());
            let amin = al0.zip_map(&al1, |p, q| p.min(q));
            acc = Some(match acc {
                None => (b, amin),
                Some((ab, aa)) => (ab.join(&b), aa.zip_map(&amin, |p, q| p.min(q))),
            });
            if piece_end >= b_us {
                return acc;
            }
            t = piece_end;
        }
    }
}

/// What the reference is doing at an instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceSample<T: Real, const M: usize> {
    /// The reference.
    pub reference: Reference<T, M>,
    /// `α` now.
    pub alpha: SVector<T, M>,
    /// `true` when no buffered segment covers the time: holding the last knot's `y*` at rest.
    pub holding: bool,
}

/// A bounded buffer of segments of at most two plans (the active one and the pending one),
/// each plan's in index order (the active plan's later segments may be stored after the
/// pending plan's).
#[derive(Clone, Debug)]
pub struct PlanBuffer<T: Real, const M: usize, const S: usize> {
    segments: Deque<Segment<T, M>, S>,
}

impl<T: Real, const M: usize, const S: usize> Default for PlanBuffer<T, M, S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real, const M: usize, const S: usize> PlanBuffer<T, M, S> {
    /// An empty buffer.
    pub const fn new() -> Self {
        Self {
            segments: Deque::new(),
        }
    }
    /// Segments stored.
    pub fn len(&self) -> usize {
        self.segments.len()
    }
    /// No segment stored.
    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }
    /// The last stored segment of `plan`.
    pub fn last_of(&self, plan: u16) -> Option<&Segment<T, M>> {
        self.segments.iter().rev().find(|s| s.plan == plan)
    }
    /// The first stored segment of `plan`.
    pub fn first_of(&self, plan: u16) -> Option<&Segment<T, M>> {
        self.segments.iter().find(|s| s.plan == plan)
    }
    /// Segment `index` of `plan`, when stored.
    pub fn find(&self, plan: u16, index: u16) -> Option<&Segment<T, M>> {
        self.segments
            .iter()
            .find(|s| s.plan == plan && s.index == index)
    }
    /// Whether segment `index` of `plan` is stored or was consumed (a duplicate).
    pub fn is_duplicate(&self, plan: u16, index: u16) -> bool {
        self.last_of(plan).is_some_and(|s| index <= s.index)
    }
    /// Stores `seg` if it continues its plan: index 0 when the plan has no segment, else the
    /// successor of the last one, starting at its end with a bit-identical boundary knot.
    pub fn push(&mut self, seg: Segment<T, M>) -> Result<(), SegmentError> {
        match self.last_of(seg.plan) {
            None if seg.index == 0 => {}
            Some(prev)
                if prev.index.checked_add(1) == Some(seg.index)
                    && !prev.last
                    && prev.end_us() == Some(seg.t0_us)
                    && prev.last_knot() == seg.first() => {}
            _ => return Err(SegmentError::OutOfOrder),
        }
        self.segments
            .push_back(seg)
            .map_err(|_| SegmentError::BufferFull)
    }
    /// Drops every segment of `plan`.
    pub fn drop_plan(&mut self, plan: u16) {
        // A plan's segments are mostly contiguous at an end (the flown plan's first, then
        // the pending one's; the flown plan's later ones may follow the pending plan's):
        // pop them there without copying the rest; rebuild only otherwise.
        while self.segments.front().is_some_and(|s| s.plan == plan) {
            self.segments.pop_front();
        }
        while self.segments.back().is_some_and(|s| s.plan == plan) {
            self.segments.pop_back();
        }
        self.retain(&|s| s.plan != plan);
    }
    /// Keeps the segments `keep` accepts, in order, in place: each is popped at the front and
    /// pushed back if kept, through one segment on the stack (`black_box`: a pop and a push
    /// on the same buffer otherwise compile to `memmove`, 1.6 KB of flash; a copy of the
    /// buffer made the drag node's peak stack 2.4 KB larger). One instance for both callers.
    #[inline(never)]
    fn retain(&mut self, keep: &dyn Fn(&Segment<T, M>) -> bool) {
        if self.segments.iter().all(keep) {
            return;
        }
        let mut left = self.segments.len();
        while let Some(s) = self.segments.pop_front() {
            let s = core::hint::black_box(s);
            if keep(&s) {
                // Cannot fail: one was popped first.
                let _ = self.segments.push_back(s);
            }
            left -= 1;
            if left == 0 {
                break;
            }
        }
    }
    /// Drops segments of `plan` that end at or before `t` when a later one of the same plan
    /// is stored (the last one is kept: it is what the node holds when the plan runs out),
    /// wherever they are stored. While a pending plan waits for its first knot, the flown
    /// plan's later segments are stored behind the pending plan's, so its earlier ones are
    /// followed by another plan's: popping at the front only while the next segment is of
    /// the same plan (as before stop 25) never freed them, the buffer filled with them, the
    /// flown plan's next segments were refused (`BufferFull`) and it ran out (found with a
    /// wing-rock re-plan led by 2.8 s: the node held its last knot for 0.65 s and left its
    /// tube).
    pub fn consume(&mut self, plan: u16, t_us: u32) {
        let Some(last) = self.last_of(plan).map(|s| s.index) else {
            return;
        };
        let spent = |s: &Segment<T, M>| {
            s.plan == plan && s.index != last && s.end_us().is_some_and(|e| e <= t_us)
        };
        while self.segments.front().is_some_and(spent) {
            self.segments.pop_front();
        }
        self.retain(&|s| !spent(s));
    }
    /// The segment of `plan` whose `[t0, end)` holds `t`, else one that ends exactly at `t`.
    fn covering(&self, plan: u16, t_us: u32) -> Option<&Segment<T, M>> {
        let mine = |s: &&Segment<T, M>| s.plan == plan;
        self.segments
            .iter()
            .filter(mine)
            .find(|s| t_us >= s.t0_us && s.end_us().is_some_and(|e| t_us < e))
            .or_else(|| self.segments.iter().filter(mine).find(|s| s.covers(t_us)))
    }
    /// The reference of `plan` at `t`, or the hold of its last knot past its end.
    pub fn sample(&self, plan: u16, t_us: u32) -> Option<ReferenceSample<T, M>> {
        if let Some((reference, alpha)) = self.covering(plan, t_us).and_then(|s| s.sample(t_us)) {
            return Some(ReferenceSample {
                reference,
                alpha,
                holding: false,
            });
        }
        let last = self.last_of(plan)?.last_knot()?;
        Some(ReferenceSample {
            reference: Reference::hold(last.y),
            alpha: last.alpha,
            holding: true,
        })
    }
    /// Sound bounds of `plan`'s reference over `[a, b]` and the least `α` there (including the
    /// hold past the buffered end); `yddot_change` is measured from `ÿ*(a)` as
    /// [`PlanBuffer::sample`] gives it.
    pub fn bounds_over(
        &self,
        plan: u16,
        a_us: u32,
        b_us: u32,
    ) -> Option<(ReferenceBounds<T, M>, SVector<T, M>)> {
        let mut acc: Option<(ReferenceBounds<T, M>, SVector<T, M>)> = None;
        let join = |acc: Option<(ReferenceBounds<T, M>, SVector<T, M>)>,
                    piece: (ReferenceBounds<T, M>, SVector<T, M>)| {
            Some(match acc {
                None => piece,
                Some((b, a)) => (b.join(&piece.0), a.zip_map(&piece.1, |p, q| p.min(q))),
            })
        };
        let base = self.sample(plan, a_us)?.reference.yddot;
        let mut t = a_us;
        loop {
            let seg = self
                .segments
                .iter()
                .find(|s| s.plan == plan && s.t0_us <= t && s.end_us().is_some_and(|e| e > t));
            let Some(seg) = seg else {
                // Past the buffered end: the hold of the last knot.
                let hold = self.sample(plan, b_us)?;
                let mut at = ReferenceBounds::at(&hold.reference);
                at.yddot_change = (hold.reference.yddot - base).abs();
                return join(acc, (at, hold.alpha));
            };
            let end = seg.end_us()?.min(b_us);
            acc = join(acc, seg.bounds_within(t, end, &base)?);
            if end >= b_us {
                return acc;
            }
            t = end;
        }
    }
}
/// The nominal state at a sample (for the switch test).
pub fn nominal_state<T: Real, const M: usize>(s: &ReferenceSample<T, M>) -> OutputState<T, M> {
    s.reference.state()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{values, Knot};

    /// Knots of the cubic `y(t) = 1 + 2t − t² + 0.5t³` (so `ÿ = −2 + 3t`, jerk 3).
    fn cubic_segment(plan: u16, index: u16, t0: f64, n: usize, dt: f64) -> PlanSegment {
        let y = |t: f64| 1.0 + 2.0 * t - t * t + 0.5 * t * t * t;
        let v = |t: f64| 2.0 - 2.0 * t + 1.5 * t * t;
        let mut knots = heapless::Vec::new();
        for k in 0..n {
            let t = t0 + k as f64 * dt;
            knots
                .push(Knot {
                    y: values([y(t) as f32]),
                    ydot: values([v(t) as f32]),
                    alpha: values([2.0]),
                })
                .unwrap();
        }
        PlanSegment {
            plan,
            index,
            last: false,
            t0_us: (t0 * 1e6).round() as u32,
            dt_us: (dt * 1e6).round() as u32,
            knots,
        }
    }

    fn limits() -> BandwidthLimits<f64> {
        BandwidthLimits::new(0.5, 4.0, 1.0).unwrap()
    }

    #[test]
    fn hermite_interpolation_reproduces_a_cubic_and_its_jerk() {
        let seg =
            Segment::<f64, 1>::from_wire(&cubic_segment(0, 0, 0.0, 5, 0.25), &limits()).unwrap();
        for j in 0..=100u32 {
            let t = f64::from(j) * 0.01;
            let (r, _) = seg.sample(j * 10_000).unwrap();
            let exact = (
                1.0 + 2.0 * t - t * t + 0.5 * t * t * t,
                2.0 - 2.0 * t + 1.5 * t * t,
                -2.0 + 3.0 * t,
            );
            // f32 knots: the interpolant is exact up to the knots' rounding.
            assert!((r.y[0] - exact.0).abs() < 1e-6, "{t}");
            assert!((r.ydot[0] - exact.1).abs() < 1e-5, "{t}");
            assert!((r.yddot[0] - exact.2).abs() < 1e-3, "{t}");
        }
    }

    #[test]
    fn step_bounds_contain_the_reference_across_knots_and_segments() {
        let mut buf = PlanBuffer::<f64, 1, 4>::new();
        let a = cubic_segment(3, 0, 0.0, 5, 0.25);
        let mut b = cubic_segment(3, 1, 1.0, 5, 0.25);
        b.knots[0] = a.knots[4].clone();
        buf.push(Segment::from_wire(&a, &limits()).unwrap())
            .unwrap();
        buf.push(Segment::from_wire(&b, &limits()).unwrap())
            .unwrap();
        // Steps that straddle a knot (0.25 s), the segment boundary (1 s) and the end (2 s).
        for (a_us, b_us) in [
            (240_000, 260_000),
            (990_000, 1_010_000),
            (1_990_000, 2_030_000),
            (0, 2_000_000),
        ] {
            let (bounds, amin) = buf.bounds_over(3, a_us, b_us).unwrap();
            assert_eq!(amin[0], 2.0);
            let base = buf.sample(3, a_us).unwrap().reference.yddot[0];
            let mut change = 0.0f64;
            for t in (a_us..=b_us).step_by(1000) {
                let r = buf.sample(3, t).unwrap().reference;
                assert!(r.y[0].abs() <= bounds.y_abs[0], "{t}");
                assert!(r.ydot[0].abs() <= bounds.ydot_abs[0], "{t}");
                assert!(r.yddot[0].abs() <= bounds.yddot_abs[0] + 1e-9, "{t}");
                change = change.max((r.yddot[0] - base).abs());
            }
            // The acceleration's change from the step's start: bounded, and exactly (ÿ* is
            // linear between knots) when the step does not run past the plan's end.
            assert!(change <= bounds.yddot_change[0] + 1e-9, "{a_us}: {change}");
            if b_us <= 2_000_000 {
                assert!(
                    bounds.yddot_change[0] - change < 1e-9,
                    "{a_us}: {} vs {change}",
                    bounds.yddot_change[0]
                );
            }
        }
        // Past the end the node holds the last knot at rest.
        let hold = buf.sample(3, 2_500_000).unwrap();
        assert!(hold.holding && hold.reference.ydot[0] == 0.0);
    }

    #[test]
    fn buffer_refuses_gaps_discontinuities_and_overflow() {
        let mut buf = PlanBuffer::<f64, 1, 2>::new();
        let a = cubic_segment(1, 0, 0.0, 3, 0.5);
        buf.push(Segment::from_wire(&a, &limits()).unwrap())
            .unwrap();
        // Index 2 before 1; index 1 not starting at the end; index 1 with a different knot.
        let skip = cubic_segment(1, 2, 1.0, 3, 0.5);
        assert_eq!(
            buf.push(Segment::from_wire(&skip, &limits()).unwrap()),
            Err(SegmentError::OutOfOrder)
        );
        let late = cubic_segment(1, 1, 1.5, 3, 0.5);
        assert_eq!(
            buf.push(Segment::from_wire(&late, &limits()).unwrap()),
            Err(SegmentError::OutOfOrder)
        );
        let mut jump = cubic_segment(1, 1, 1.0, 3, 0.5);
        jump.knots[0].y[0] += 1e-3;
        assert_eq!(
            buf.push(Segment::from_wire(&jump, &limits()).unwrap()),
            Err(SegmentError::OutOfOrder)
        );
        let good = cubic_segment(1, 1, 1.0, 3, 0.5);
        buf.push(Segment::from_wire(&good, &limits()).unwrap())
            .unwrap();
        let other = cubic_segment(2, 0, 2.0, 3, 0.5);
        assert_eq!(
            buf.push(Segment::from_wire(&other, &limits()).unwrap()),
            Err(SegmentError::BufferFull)
        );
        // Bad values never reach the buffer.
        let mut nan = cubic_segment(2, 0, 2.0, 3, 0.5);
        nan.knots[1].ydot[0] = f32::NAN;
        assert_eq!(
            Segment::<f64, 1>::from_wire(&nan, &limits()),
            Err(SegmentError::InvalidValue)
        );
        let mut fast = cubic_segment(2, 0, 2.0, 3, 0.5);
        fast.knots[1].alpha[0] = 3.0;
        assert_eq!(
            Segment::<f64, 1>::from_wire(&fast, &limits()),
            Err(SegmentError::BandwidthOutOfRange)
        );
        let mut wide = cubic_segment(2, 0, 2.0, 3, 0.5);
        wide.knots[1].y.push(0.0).unwrap();
        assert_eq!(
            Segment::<f64, 1>::from_wire(&wide, &limits()),
            Err(SegmentError::WrongDimensions)
        );
        // Consuming keeps the plan's last segment.
        buf.consume(1, 5_000_000);
        assert_eq!(buf.len(), 1);
    }

    /// The flown plan's segments stored behind a pending plan's (the pending plan arrived
    /// first, the flown plan kept streaming) are freed once flown: the flown plan can keep
    /// streaming into a full buffer for as long as the pending plan waits.
    #[test]
    fn flown_segments_behind_a_pending_plan_are_freed() {
        let mut buf = PlanBuffer::<f64, 1, 4>::new();
        let push = |buf: &mut PlanBuffer<f64, 1, 4>, plan: u16, index: u16| {
            let seg = cubic_segment(
                plan,
                index,
                f64::from(index) + f64::from(plan - 1) * 50.0,
                3,
                0.5,
            );
            buf.push(Segment::from_wire(&seg, &limits()).unwrap())
        };
        push(&mut buf, 1, 0).unwrap();
        // Plan 2 is pending from t = 50 s: two segments stored early.
        push(&mut buf, 2, 0).unwrap();
        push(&mut buf, 2, 1).unwrap();
        // Plan 1 streams on, one segment per second, consumed as it is flown.
        for index in 1..40u16 {
            buf.consume(1, u32::from(index) * 1_000_000);
            push(&mut buf, 1, index).unwrap_or_else(|e| panic!("segment {index}: {e:?}"));
            let sample = buf
                .sample(1, u32::from(index) * 1_000_000 + 500_000)
                .unwrap();
            assert!(!sample.holding, "segment {index}");
            assert_eq!(buf.len(), 4);
        }
        // Plan 2's segments are untouched, and the flown plan's last one is kept.
        assert_eq!(buf.first_of(2).map(|s| s.index), Some(0));
        assert_eq!(buf.last_of(2).map(|s| s.index), Some(1));
        buf.consume(1, 100_000_000);
        assert_eq!(buf.len(), 3);
        assert_eq!(buf.last_of(1).map(|s| s.index), Some(39));
    }
}
