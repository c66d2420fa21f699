//! The problem an SQP call solves, as the caller states it:
//!
//! ```text
//! min_z Σ_k w_k (z_k − ẑ_k)²   s.t.  g_i(z) ≤ 0  (every row i, in a fixed order),  lo ≤ z ≤ hi
//! ```
//!
//! [`Nlp`] evaluates the rows `g` (and, when asked, their gradients) at a point; [`Objective`]
//! holds the cost's target and weights, the box, and the scales the SQP measures steps in.
//!
//! Contract: an `Nlp` returns the same rows, in the same order, at every point; the helpers are
//! pure.

use crate::constraints::ConstraintKind;

/// Constraint rows evaluated at one point: `g[i]`, and row-major gradients `grad[i * n + k]`.
#[derive(Clone, Debug, Default)]
pub(crate) struct Rows {
    pub g: Vec<f64>,
    pub grad: Vec<f64>,
    pub kind: Vec<ConstraintKind>,
}

impl Rows {
    pub fn clear(&mut self) {
        self.g.clear();
        self.grad.clear();
        self.kind.clear();
    }

    /// Largest `max(0, g_i)`.
    pub fn max_violation(&self) -> f64 {
        self.g.iter().fold(0.0, |m, &g| m.max(g))
    }

    pub(super) fn l1_violation(&self) -> f64 {
        self.g.iter().map(|g| g.max(0.0)).sum()
    }
}

/// The constraint side of a problem: evaluates every row (always the same rows, in order).
pub(crate) trait Nlp {
    fn n(&self) -> usize;
    fn eval(&mut self, z: &[f64], with_jac: bool, rows: &mut Rows);
}

/// The cost and box of a problem.
pub(crate) struct Objective<'a> {
    pub target: &'a [f64],
    pub weights: &'a [f64],
    pub lo: &'a [f64],
    pub hi: &'a [f64],
    pub scales: &'a [f64],
}

impl Objective<'_> {
    pub fn cost(&self, z: &[f64]) -> f64 {
        (0..z.len())
            .map(|k| self.weights[k] * (z[k] - self.target[k]).powi(2))
            .sum()
    }

    pub fn bound_violation(&self, z: &[f64]) -> f64 {
        (0..z.len()).fold(0.0, |m: f64, k| {
            m.max(self.lo[k] - z[k]).max(z[k] - self.hi[k])
        })
    }

    /// `z` clamped into the box.
    pub fn project(&self, z: &[f64]) -> Vec<f64> {
        (0..z.len())
            .map(|k| z[k].clamp(self.lo[k], self.hi[k]))
            .collect()
    }
}
