//! Boykov–Kolmogorov max-flow and α-expansion: the energy minimiser of METHOD.md Step 2
//! ("material identification"), independent of CT.
//!
//! - [`bk`]: s-t min-cut / max-flow on sparse graphs by Boykov & Kolmogorov (2004, "An
//!   Experimental Comparison of Min-Cut/Max-Flow Algorithms for Energy Minimization in
//!   Vision"): two search trees, grown from the source and the sink and reused between
//!   augmentations (growth, augmentation, adoption of orphans). Terminal capacities are set
//!   with [`Graph::add_tweights`], arcs live in flat CSR arrays with `u32` indices.
//! - [`expansion`]: α-expansion (Boykov, Veksler & Zabih 2001) for the Potts model
//!   `E(l) = Σ_i D_i(l_i) + Σ_(i,j) w_ij [l_i ≠ l_j]`; each move is one min-cut on a graph
//!   whose topology is built once and whose capacities are refilled per move.
//! - [`components`]: union-find over the edges, so every connected component can be solved
//!   on its own (the pipeline driver runs them on its rayon pool; this module owns no
//!   threads except inside the explicit [`solve_all`] convenience, which borrows a pool).
//!
//! The capacity/energy type is generic ([`Capacity`]): `i32`/`i64` give exact arithmetic
//! (property tests), `f32`/`f64` are for real energies (residuals compare with `> 0`).

pub mod bk;
pub mod components;
pub mod expansion;

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Neg, Sub, SubAssign};

pub use bk::{EdgeId, Graph};
pub use components::{Component, LocalEdge, components};
pub use expansion::{
    ExpansionOptions, ExpansionResult, ExpansionStats, MAX_ROUNDS, PottsProblem, Solution,
    SolveStats, expand, expand_with, solve, solve_all, solve_all_with, solve_component,
    solve_component_with, solve_from, solve_with,
};

/// Largest node count a [`Graph`] accepts: node ids are `u32` and the top values are
/// reserved as markers.
pub const MAX_NODES: usize = (u32::MAX - 3) as usize;
/// Largest arc count (two arcs per edge) a [`Graph`] accepts.
pub const MAX_ARCS: usize = (u32::MAX - 3) as usize;

/// Errors of graph construction and of Potts problem validation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MaxflowError {
    #[error("graph has {n_nodes} nodes; at most {max} are supported (32-bit node indices)")]
    TooManyNodes { n_nodes: usize, max: usize },
    #[error("graph would have {n_arcs} arcs (two per edge); at most {max} are supported")]
    TooManyArcs { n_arcs: usize, max: usize },
    #[error("node {node} is out of range: the graph has {n_nodes} nodes")]
    NodeOutOfRange { node: usize, n_nodes: usize },
    #[error("edge {edge} is out of range: the graph has {n_edges} edges")]
    EdgeOutOfRange { edge: usize, n_edges: usize },
    #[error("self-loop at node {node}: an edge must join two different nodes")]
    SelfLoop { node: usize },
    #[error("{len} initial labels for {n_nodes} nodes, or a label of {n_labels} or more")]
    InitialLabels {
        len: usize,
        n_nodes: usize,
        n_labels: usize,
    },
    #[error("a Potts problem needs at least one label, got n_labels = 0")]
    NoLabels,
    #[error("n_labels = {n_labels} does not fit 32-bit labels")]
    TooManyLabels { n_labels: usize },
    #[error("unary table has {len} entries, which is not a multiple of n_labels = {n_labels}")]
    UnaryShape { len: usize, n_labels: usize },
    #[error("unary cost of node {node}, label {label} is {value}; expected a finite number")]
    NonFiniteUnary {
        node: usize,
        label: usize,
        value: String,
    },
    #[error("edge {edge} ({i}, {j}): node {node} is out of range 0..{n_nodes}")]
    EdgeNodeOutOfRange {
        edge: usize,
        i: u32,
        j: u32,
        node: u32,
        n_nodes: usize,
    },
    #[error("edge {edge} ({i}, {j}) has weight {value}; expected a finite number >= 0")]
    BadWeight {
        edge: usize,
        i: u32,
        j: u32,
        value: String,
    },
    #[error(
        "component edge for problem edge {edge} joins nodes ({gi}, {gj}), but that edge is \
         ({i}, {j}): the component belongs to another problem"
    )]
    ComponentEdgeMismatch {
        edge: usize,
        gi: u32,
        gj: u32,
        i: u32,
        j: u32,
    },
    #[error("labelling has {len} entries; expected one per node ({n_nodes})")]
    LabelsLength { len: usize, n_nodes: usize },
    #[error("node {node} has label {label}; expected a label in 0..{n_labels}")]
    LabelOutOfRange {
        node: usize,
        label: u32,
        n_labels: usize,
    },
}

/// A capacity / energy value: an ordered group under addition with a zero.
///
/// Integers are exact. Floats are compared with `> 0` for "has residual capacity" (never
/// `!= 0`), and α-expansion uses [`Capacity::is_real_decrease`] so that rounding noise does
/// not count as progress.
pub trait Capacity:
    Copy
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + Default
    + Debug
    + Send
    + Sync
    + 'static
{
    const ZERO: Self;
    /// `self > 0`: "has residual capacity". False for NaN.
    #[inline]
    fn is_positive(self) -> bool {
        self > Self::ZERO
    }
    /// False for NaN and infinities; always true for integers.
    fn is_finite_value(self) -> bool;
    /// Absolute value.
    fn abs_value(self) -> Self;
    /// Whether an energy change `delta`, computed from terms whose magnitudes sum to
    /// `magnitude`, is a decrease beyond rounding noise. Exact types: `delta < 0`.
    fn is_real_decrease(delta: Self, magnitude: Self) -> bool;
    /// Lossy conversion for reports.
    fn to_f64(self) -> f64;
}

macro_rules! int_capacity {
    ($($t:ty),*) => {$(
        impl Capacity for $t {
            const ZERO: Self = 0;
            #[inline]
            fn is_finite_value(self) -> bool {
                true
            }
            #[inline]
            fn abs_value(self) -> Self {
                self.abs()
            }
            #[inline]
            fn is_real_decrease(delta: Self, _magnitude: Self) -> bool {
                delta < 0
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
        }
    )*};
}
int_capacity!(i32, i64);

macro_rules! float_capacity {
    ($($t:ty),*) => {$(
        impl Capacity for $t {
            const ZERO: Self = 0.0;
            #[inline]
            fn is_finite_value(self) -> bool {
                self.is_finite()
            }
            #[inline]
            fn abs_value(self) -> Self {
                self.abs()
            }
            #[inline]
            fn is_real_decrease(delta: Self, magnitude: Self) -> bool {
                // A sum of k terms carries a rounding error of at most ~k·ε·Σ|terms|; the
                // terms of one move's delta are few per changed node, so 64·ε·Σ|terms| is a
                // safe noise floor that still lets every genuine improvement count.
                delta < -(64.0 * <$t>::EPSILON * magnitude)
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
        }
    )*};
}
float_capacity!(f32, f64);
