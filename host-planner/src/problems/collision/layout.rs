//! The subproblem's variables, named ([`Layout`]): the columns of one knot's block, so that
//! no constraint family does offset arithmetic of its own.
//!
//! Each of the `N + 1` knots owns a block of consecutive columns. Per output `i`
//! (`M` each): the boundary layer `Φ`, the tube `Ω`, the bandwidth `α`, the forcing `w`
//! (SPEC §3's `w = Δ_F(x*) + Δ_B|u*| + D + η`, linearised), the speed magnitude `m ≥ |v|`,
//! the velocity `v`, the position `r`, the acceleration `a`, the effort `e`, the feedback
//! terms `b` (SPEC §4's `ū_fb = ‖b‖`) and — with input-gain uncertainty only — the command
//! magnitudes `q ≥ |u*|`; then one column each for `s_e ≥ ‖e‖` and `s_b ≥ ‖b‖`, the speed
//! and actuator slacks, one slack per obstacle, the velocity bump `β` (`M`), and with a
//! free horizon the knot's copy of the knot spacing `T`.
//!
//! The order only matters to the fill of Clarabel's KKT factorisation (its AMD ordering
//! breaks ties by it): measured on `collision-dtmpc`, this order takes 1.2 ms per
//! interior-point iteration where `r, v, m, w, a, e, α, Φ, Ω, b` took 1.5 ms, and the bump
//! in the middle of the block doubled the time.

use std::ops::Range;

/// A per-output field of a knot's block (`M` consecutive columns).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Field {
    Phi,
    Omega,
    Alpha,
    Forcing,
    Speed,
    Velocity,
    Position,
    Acceleration,
    Effort,
    Feedback,
    CommandMagnitude,
    Bump,
}

/// The columns of a subproblem: `knots` blocks of [`Layout::width`] columns.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct Layout {
    m: usize,
    knots: usize,
    width: usize,
    obstacles: usize,
    /// Offsets of the per-output fields in a block (`None`: not in this problem).
    fields: [Option<usize>; 12],
    effort_norm: usize,
    feedback_norm: usize,
    speed_slack: usize,
    actuator_slack: usize,
    obstacle_slacks: usize,
    time: Option<usize>,
}

impl Layout {
    /// The layout of a problem with `m` outputs, `knots` knots and `obstacles` obstacles,
    /// with the command magnitudes `q` when the input gain is uncertain and the knot
    /// spacing when the horizon is free.
    pub(super) fn new(
        m: usize,
        knots: usize,
        obstacles: usize,
        input_gain: bool,
        free_time: bool,
    ) -> Self {
        let mut fields = [None; 12];
        let mut at = 0;
        let mut take = |f: Field, fields: &mut [Option<usize>; 12], n: usize| {
            fields[f as usize] = Some(at);
            at += n;
        };
        for f in [
            Field::Phi,
            Field::Omega,
            Field::Alpha,
            Field::Forcing,
            Field::Speed,
            Field::Velocity,
            Field::Position,
            Field::Acceleration,
            Field::Effort,
            Field::Feedback,
        ] {
            take(f, &mut fields, m);
        }
        if input_gain {
            take(Field::CommandMagnitude, &mut fields, m);
        }
        let effort_norm = at;
        let feedback_norm = at + 1;
        let speed_slack = at + 2;
        let actuator_slack = at + 3;
        let obstacle_slacks = at + 4;
        at += 4 + obstacles;
        fields[Field::Bump as usize] = Some(at);
        at += m;
        let time = free_time.then_some(at);
        at += usize::from(free_time);
        Self {
            m,
            knots,
            width: at,
            obstacles,
            fields,
            effort_norm,
            feedback_norm,
            speed_slack,
            actuator_slack,
            obstacle_slacks,
            time,
        }
    }

    /// Columns in all.
    pub(super) fn columns(&self) -> usize {
        self.width * self.knots
    }

    /// Columns per knot.
    #[cfg(test)]
    pub(super) fn width(&self) -> usize {
        self.width
    }

    fn field(&self, f: Field, k: usize, i: usize) -> usize {
        debug_assert!(i < self.m && k < self.knots);
        let off = self.fields[f as usize].unwrap_or(usize::MAX);
        self.width * k + off + i
    }

    /// `Φ_k,i`.
    pub(super) fn phi(&self, k: usize, i: usize) -> usize {
        self.field(Field::Phi, k, i)
    }
    /// `Ω_k,i`.
    pub(super) fn omega(&self, k: usize, i: usize) -> usize {
        self.field(Field::Omega, k, i)
    }
    /// `α_k,i`.
    pub(super) fn alpha(&self, k: usize, i: usize) -> usize {
        self.field(Field::Alpha, k, i)
    }
    /// The forcing `w_k,i`.
    pub(super) fn forcing(&self, k: usize, i: usize) -> usize {
        self.field(Field::Forcing, k, i)
    }
    /// The speed magnitude `m_k,i ≥ |v_k,i|`.
    pub(super) fn speed(&self, k: usize, i: usize) -> usize {
        self.field(Field::Speed, k, i)
    }
    /// `v_k,i`.
    pub(super) fn velocity(&self, k: usize, i: usize) -> usize {
        self.field(Field::Velocity, k, i)
    }
    /// `r_k,i`.
    pub(super) fn position(&self, k: usize, i: usize) -> usize {
        self.field(Field::Position, k, i)
    }
    /// `a_k,i`.
    pub(super) fn acceleration(&self, k: usize, i: usize) -> usize {
        self.field(Field::Acceleration, k, i)
    }
    /// The effort `e_k,i`.
    pub(super) fn effort(&self, k: usize, i: usize) -> usize {
        self.field(Field::Effort, k, i)
    }
    /// The feedback term `b_k,i`.
    pub(super) fn feedback(&self, k: usize, i: usize) -> usize {
        self.field(Field::Feedback, k, i)
    }
    /// The command magnitude `q_k,i ≥ |u*_k,i|` (uncertain input gain only).
    pub(super) fn command_magnitude(&self, k: usize, i: usize) -> usize {
        self.field(Field::CommandMagnitude, k, i)
    }
    /// Whether the layout has the command magnitudes (an uncertain input gain).
    pub(super) fn has_command_magnitude(&self) -> bool {
        self.fields[Field::CommandMagnitude as usize].is_some()
    }
    /// The velocity bump `β_k,i` (the spline's rise above its chord between knots).
    pub(super) fn bump(&self, k: usize, i: usize) -> usize {
        self.field(Field::Bump, k, i)
    }
    /// `s_e,k ≥ ‖e_k‖`.
    pub(super) fn effort_norm(&self, k: usize) -> usize {
        self.width * k + self.effort_norm
    }
    /// `s_b,k ≥ ‖b_k‖`.
    pub(super) fn feedback_norm(&self, k: usize) -> usize {
        self.width * k + self.feedback_norm
    }
    /// The speed rows' slack of knot `k`.
    pub(super) fn speed_slack(&self, k: usize) -> usize {
        self.width * k + self.speed_slack
    }
    /// The actuator row's slack of knot `k`.
    pub(super) fn actuator_slack(&self, k: usize) -> usize {
        self.width * k + self.actuator_slack
    }
    /// Obstacle `o`'s slack at knot `k`.
    pub(super) fn obstacle_slack(&self, k: usize, o: usize) -> usize {
        debug_assert!(o < self.obstacles);
        self.width * k + self.obstacle_slacks + o
    }
    /// Every slack of knot `k` (speed, actuator, obstacles), consecutive.
    pub(super) fn slacks(&self, k: usize) -> Range<usize> {
        let first = self.width * k + self.speed_slack;
        first..first + 2 + self.obstacles
    }
    /// Knot `k`'s copy of the knot spacing `T` (free horizon only).
    pub(super) fn time(&self, k: usize) -> Option<usize> {
        self.time.map(|t| self.width * k + t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every named column is used once, inside its knot's block, and the blocks tile the
    /// columns with nothing left over.
    #[test]
    fn every_column_has_one_name_and_the_blocks_tile_the_problem() {
        for (m, obstacles, gain, free) in [
            (3, 5, false, false),
            (2, 2, true, true),
            (1, 0, false, true),
        ] {
            let l = Layout::new(m, 4, obstacles, gain, free);
            let mut seen = vec![0usize; l.columns()];
            for k in 0..4 {
                let mut cols: Vec<usize> = Vec::new();
                for i in 0..m {
                    cols.extend([
                        l.phi(k, i),
                        l.omega(k, i),
                        l.alpha(k, i),
                        l.forcing(k, i),
                        l.speed(k, i),
                        l.velocity(k, i),
                        l.position(k, i),
                        l.acceleration(k, i),
                        l.effort(k, i),
                        l.feedback(k, i),
                        l.bump(k, i),
                    ]);
                    if gain {
                        cols.push(l.command_magnitude(k, i));
                    }
                }
                cols.extend([l.effort_norm(k), l.feedback_norm(k)]);
                cols.extend(l.slacks(k));
                cols.extend(l.time(k));
                assert_eq!(l.speed_slack(k), l.slacks(k).start);
                for o in 0..obstacles {
                    assert!(l.slacks(k).contains(&l.obstacle_slack(k, o)));
                }
                for c in cols {
                    assert!((l.width() * k..l.width() * (k + 1)).contains(&c));
                    seen[c] += 1;
                }
            }
            assert!(seen.iter().all(|&n| n == 1), "{seen:?}");
        }
    }
}
