//! α-expansion for the Potts model (Boykov, Veksler & Zabih, PAMI 2001): the minimiser of
//! METHOD.md Step 2's energy
//!
//! ```text
//! E(l) = Σ_i D_i(l_i) + Σ_(i,j) w_ij [l_i ≠ l_j],   w_ij ≥ 0.
//! ```
//!
//! Start from the argmin of the unaries; for each label α in turn, find the best labelling
//! in which every node either keeps its label or switches to α (one s-t min-cut, exact
//! because the Potts term is a metric), and apply it if it lowers `E`. Stop once a full
//! cycle of labels lowers nothing beyond rounding noise. The result is within a factor 2 of
//! the optimum for non-negative unaries (BVZ Theorem 6.1).
//!
//! The move graph (node on the source side ⇔ it takes α; cut cost = move energy):
//!
//! | pair `(l_i, l_j)`        | arcs / terminal terms                               |
//! |--------------------------|-----------------------------------------------------|
//! | both α                   | nothing                                             |
//! | `l_i = α ≠ l_j`          | `j`: `+w` to the source (paid if `j` keeps `l_j`)   |
//! | `l_i = l_j ≠ α`          | `i → j` and `j → i` both `w`                        |
//! | `l_i ≠ l_j`, neither α   | smaller-index node `i`: `+w` to the source, `i → j = w` |
//!
//! plus `D_i(l_i)` source → `i` and `D_i(α)` `i` → sink for every non-α node (an α node
//! is fixed: no capacity at all). The last row is `w·[not both take α] = w·[i keeps] +
//! w·[i takes α, j keeps]`; choosing the smaller index makes the construction independent
//! of edge direction and exact for integer energies. The graph's topology (CSR) is built
//! once per component; a cold move refills all capacities in one sequential sweep. A
//! *warm* move (default, [`ExpansionOptions::warm_starts`]) starts instead from the
//! residual graph and search trees of the same α's previous move, updated only at the
//! nodes whose label changed since and at their neighbours (capacity decreases below the
//! flow are booked to the terminals, Kohli & Torr 2005); after the first round few labels
//! change, so later moves cost a fraction of a cold one. The price is one parked residual
//! graph per label.
//!
//! BK returns the *smallest* source side of all minimum cuts (the residual-reachable set),
//! i.e. the fewest switches to α: a move that cannot lower `E` changes nothing, and the
//! move on a union of components is the union of the per-component moves. Hence solving
//! components separately ([`solve`]) gives exactly the labels of the whole ([`expand`]) in
//! exact arithmetic.

use rayon::prelude::*;

use super::bk::{FlowState, Graph};
use super::components::{Component, components};
use super::{Capacity, MAX_ARCS, MAX_NODES, MaxflowError};

/// Upper bound on label cycles per component; α-expansion converges in a handful, the cap
/// only guards against pathological rounding (reported as `converged == false`).
pub const MAX_ROUNDS: usize = 100;

/// A Potts labelling problem, validated on construction.
#[derive(Clone, Debug, PartialEq)]
pub struct PottsProblem<T> {
    n_labels: usize,
    unary: Vec<T>,
    edges: Vec<(u32, u32, T)>,
}

impl<T: Capacity> PottsProblem<T> {
    /// `unary` holds `n_nodes × n_labels` costs, one row per node (`unary[i * n_labels +
    /// l] = D_i(l)`); `edges` are `(i, j, w_ij)` with finite `w_ij ≥ 0` (zero-weight edges
    /// and self-loops are allowed and contribute nothing).
    pub fn new(
        n_labels: usize,
        unary: Vec<T>,
        edges: Vec<(u32, u32, T)>,
    ) -> Result<Self, MaxflowError> {
        if n_labels == 0 {
            return Err(MaxflowError::NoLabels);
        }
        if n_labels > u32::MAX as usize {
            return Err(MaxflowError::TooManyLabels { n_labels });
        }
        if !unary.len().is_multiple_of(n_labels) {
            return Err(MaxflowError::UnaryShape {
                len: unary.len(),
                n_labels,
            });
        }
        let n_nodes = unary.len() / n_labels;
        if n_nodes > MAX_NODES {
            return Err(MaxflowError::TooManyNodes {
                n_nodes,
                max: MAX_NODES,
            });
        }
        if edges.len() > MAX_ARCS / 2 {
            return Err(MaxflowError::TooManyArcs {
                n_arcs: 2 * edges.len(),
                max: MAX_ARCS,
            });
        }
        if let Some(k) = unary.iter().position(|v| !v.is_finite_value()) {
            return Err(MaxflowError::NonFiniteUnary {
                node: k / n_labels,
                label: k % n_labels,
                value: format!("{:?}", unary[k]),
            });
        }
        for (e, &(i, j, w)) in edges.iter().enumerate() {
            for node in [i, j] {
                if node as usize >= n_nodes {
                    return Err(MaxflowError::EdgeNodeOutOfRange {
                        edge: e,
                        i,
                        j,
                        node,
                        n_nodes,
                    });
                }
            }
            if !w.is_finite_value() || w < T::ZERO {
                return Err(MaxflowError::BadWeight {
                    edge: e,
                    i,
                    j,
                    value: format!("{w:?}"),
                });
            }
        }
        Ok(PottsProblem {
            n_labels,
            unary,
            edges,
        })
    }

    pub fn n_nodes(&self) -> usize {
        self.unary.len() / self.n_labels
    }

    pub fn n_labels(&self) -> usize {
        self.n_labels
    }

    /// All unary costs, row per node.
    pub fn unary(&self) -> &[T] {
        &self.unary
    }

    /// `D_i(·)` of node `i`.
    pub fn unary_row(&self, i: usize) -> &[T] {
        &self.unary[i * self.n_labels..(i + 1) * self.n_labels]
    }

    pub fn edges(&self) -> &[(u32, u32, T)] {
        &self.edges
    }

    pub fn into_parts(self) -> (usize, Vec<T>, Vec<(u32, u32, T)>) {
        (self.n_labels, self.unary, self.edges)
    }

    /// `E(labels)`, summed in node then edge order.
    pub fn energy(&self, labels: &[u32]) -> Result<T, MaxflowError> {
        if labels.len() != self.n_nodes() {
            return Err(MaxflowError::LabelsLength {
                len: labels.len(),
                n_nodes: self.n_nodes(),
            });
        }
        if let Some(node) = labels.iter().position(|&l| l as usize >= self.n_labels) {
            return Err(MaxflowError::LabelOutOfRange {
                node,
                label: labels[node],
                n_labels: self.n_labels,
            });
        }
        Ok(self.energy_unchecked(labels))
    }

    fn energy_unchecked(&self, labels: &[u32]) -> T {
        let mut e = T::ZERO;
        for (row, &l) in self.unary.chunks_exact(self.n_labels).zip(labels) {
            e += row[l as usize];
        }
        for &(i, j, w) in &self.edges {
            if labels[i as usize] != labels[j as usize] {
                e += w;
            }
        }
        e
    }

    /// The initial labelling: per node the label of least unary cost (lowest label on ties).
    pub fn argmin_labels(&self) -> Vec<u32> {
        self.unary.chunks_exact(self.n_labels).map(argmin).collect()
    }
}

fn argmin<T: Capacity>(row: &[T]) -> u32 {
    let mut best = 0;
    for (l, &v) in row.iter().enumerate().skip(1) {
        if v < row[best] {
            best = l;
        }
    }
    best as u32
}

/// How one α-expansion run went.
#[derive(Clone, Debug, PartialEq)]
pub struct ExpansionStats<T> {
    /// Label cycles started (the last one may stop early).
    pub rounds: usize,
    /// Min-cuts computed.
    pub moves: usize,
    /// Moves skipped because the labels had not changed since that α's last move (such a
    /// move is a no-op: the labelling is already the best of its α-expansions).
    pub skipped_moves: usize,
    /// Computed moves that were re-solved from the label's previous residual graph.
    pub warm_moves: usize,
    /// Energy of the argmin labelling.
    pub initial_energy: T,
    /// Energy after each computed move (never above its predecessor).
    pub energies: Vec<T>,
    /// False only if [`ExpansionOptions::max_rounds`] stopped the loop.
    pub converged: bool,
    /// Heap bytes of the solver (graph, parked residual graphs, arc weights, labels) at
    /// the end, i.e. at its peak.
    pub solver_bytes: usize,
}

/// Labels (in the component's local order) and stats of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct ExpansionResult<T> {
    pub labels: Vec<u32>,
    /// Energy of `labels` over the component's nodes and edges, summed afresh.
    pub energy: T,
    pub stats: ExpansionStats<T>,
}

/// Stats of a whole-problem solve.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveStats<T> {
    /// Nodes with no positive-weight edge (labelled by argmin, no graph).
    pub isolated_nodes: usize,
    /// Per component, in the order of [`components`].
    pub components: Vec<ExpansionStats<T>>,
}

impl<T> SolveStats<T> {
    pub fn max_rounds(&self) -> usize {
        self.components.iter().map(|c| c.rounds).max().unwrap_or(0)
    }
    pub fn total_moves(&self) -> usize {
        self.components.iter().map(|c| c.moves).sum()
    }
    pub fn all_converged(&self) -> bool {
        self.components.iter().all(|c| c.converged)
    }
}

/// Labels of every node (global order), their energy, stats.
#[derive(Clone, Debug, PartialEq)]
pub struct Solution<T> {
    pub labels: Vec<u32>,
    pub energy: T,
    pub stats: SolveStats<T>,
}

/// Settings of the expansion loop; [`Default`] is what [`solve`] and friends use.
#[derive(Clone, Debug, PartialEq)]
pub struct ExpansionOptions {
    /// Re-solve a label's move from the residual graph and search trees of its previous
    /// move when few labels changed since (Kohli & Torr's dynamic cuts): exact, much
    /// faster in later rounds, but keeps one residual graph per label (node states and
    /// arc capacities, see [`ExpansionStats::solver_bytes`]).
    pub warm_starts: bool,
    /// Cap on label cycles; hitting it is reported as `converged == false`.
    pub max_rounds: usize,
}

impl Default for ExpansionOptions {
    fn default() -> Self {
        ExpansionOptions {
            warm_starts: true,
            max_rounds: MAX_ROUNDS,
        }
    }
}

/// α-expansion of one component (from [`components`] or [`Component::whole`]) of `problem`.
/// Errors if the component does not belong to `problem`.
pub fn solve_component<T: Capacity>(
    problem: &PottsProblem<T>,
    component: &Component,
) -> Result<ExpansionResult<T>, MaxflowError> {
    solve_component_with(problem, component, &ExpansionOptions::default())
}

/// [`solve_component`] with explicit options.
pub fn solve_component_with<T: Capacity>(
    problem: &PottsProblem<T>,
    component: &Component,
    options: &ExpansionOptions,
) -> Result<ExpansionResult<T>, MaxflowError> {
    check_component(problem, component)?;
    Ok(run_component(problem, component, options))
}

/// α-expansion of the whole problem as one graph, without splitting into components.
pub fn expand<T: Capacity>(problem: &PottsProblem<T>) -> ExpansionResult<T> {
    expand_with(problem, &ExpansionOptions::default())
}

/// [`expand`] with explicit options.
pub fn expand_with<T: Capacity>(
    problem: &PottsProblem<T>,
    options: &ExpansionOptions,
) -> ExpansionResult<T> {
    run_component(problem, &Component::whole(problem), options)
}

/// Split into components, solve each in turn on this thread, assemble.
pub fn solve<T: Capacity>(problem: &PottsProblem<T>) -> Solution<T> {
    solve_with(problem, &ExpansionOptions::default())
}

/// [`solve`] with explicit options.
pub fn solve_with<T: Capacity>(
    problem: &PottsProblem<T>,
    options: &ExpansionOptions,
) -> Solution<T> {
    let comps = components(problem);
    let results: Vec<ExpansionResult<T>> = comps
        .iter()
        .map(|c| run_component(problem, c, options))
        .collect();
    assemble(problem, &comps, results)
}

/// As [`solve`], with the components spread over `pool`; the result is identical to
/// [`solve`]'s (each component is solved by the same pure, single-threaded code).
pub fn solve_all<T: Capacity>(problem: &PottsProblem<T>, pool: &rayon::ThreadPool) -> Solution<T> {
    solve_all_with(problem, pool, &ExpansionOptions::default())
}

/// [`solve_all`] with explicit options.
pub fn solve_all_with<T: Capacity>(
    problem: &PottsProblem<T>,
    pool: &rayon::ThreadPool,
    options: &ExpansionOptions,
) -> Solution<T> {
    let comps = components(problem);
    let results: Vec<ExpansionResult<T>> = pool.install(|| {
        comps
            .par_iter()
            .with_max_len(1)
            .map(|c| run_component(problem, c, options))
            .collect()
    });
    assemble(problem, &comps, results)
}

/// As [`solve`], but every component's α-expansion starts from `initial` (one label per
/// node) instead of the argmin of the unaries; isolated nodes still take their argmin.
/// A block of a larger problem solved with its neighbours' labels fixed (folded into
/// its unaries) starts from its current labels, so re-solving never raises the energy.
pub fn solve_from<T: Capacity>(
    problem: &PottsProblem<T>,
    initial: &[u32],
) -> Result<Solution<T>, MaxflowError> {
    if initial.len() != problem.n_nodes()
        || initial.iter().any(|&l| l as usize >= problem.n_labels())
    {
        return Err(MaxflowError::InitialLabels {
            len: initial.len(),
            n_nodes: problem.n_nodes(),
            n_labels: problem.n_labels(),
        });
    }
    let options = ExpansionOptions::default();
    let comps = components(problem);
    let results: Vec<ExpansionResult<T>> = comps
        .iter()
        .map(|c| {
            let start: Vec<u32> = c.nodes.iter().map(|&v| initial[v as usize]).collect();
            run_component_from(problem, c, &options, Some(start))
        })
        .collect();
    Ok(assemble(problem, &comps, results))
}

fn assemble<T: Capacity>(
    problem: &PottsProblem<T>,
    comps: &[Component],
    results: Vec<ExpansionResult<T>>,
) -> Solution<T> {
    let mut labels = problem.argmin_labels();
    let mut in_components = 0;
    let mut stats = Vec::with_capacity(results.len());
    for (c, r) in comps.iter().zip(results) {
        for (&v, &l) in c.nodes.iter().zip(&r.labels) {
            labels[v as usize] = l;
        }
        in_components += c.nodes.len();
        stats.push(r.stats);
    }
    let energy = problem.energy_unchecked(&labels);
    Solution {
        labels,
        energy,
        stats: SolveStats {
            isolated_nodes: problem.n_nodes() - in_components,
            components: stats,
        },
    }
}

fn check_component<T: Capacity>(
    problem: &PottsProblem<T>,
    c: &Component,
) -> Result<(), MaxflowError> {
    let n = problem.n_nodes();
    let local_n = c.nodes.len();
    if let Some(&v) = c.nodes.iter().find(|&&v| v as usize >= n) {
        return Err(MaxflowError::NodeOutOfRange {
            node: v as usize,
            n_nodes: n,
        });
    }
    for le in &c.edges {
        let edge = le.edge as usize;
        let Some(&(i, j, _)) = problem.edges().get(edge) else {
            return Err(MaxflowError::EdgeOutOfRange {
                edge,
                n_edges: problem.edges().len(),
            });
        };
        for node in [le.i, le.j] {
            if node as usize >= local_n {
                return Err(MaxflowError::NodeOutOfRange {
                    node: node as usize,
                    n_nodes: local_n,
                });
            }
        }
        let (gi, gj) = (c.nodes[le.i as usize], c.nodes[le.j as usize]);
        if (gi, gj) != (i, j) {
            return Err(MaxflowError::ComponentEdgeMismatch { edge, gi, gj, i, j });
        }
        if le.i == le.j {
            return Err(MaxflowError::SelfLoop { node: i as usize });
        }
    }
    Ok(())
}

/// The expansion loop over a component already known to match `problem`.
fn run_component<T: Capacity>(
    problem: &PottsProblem<T>,
    comp: &Component,
    options: &ExpansionOptions,
) -> ExpansionResult<T> {
    run_component_from(problem, comp, options, None)
}

/// [`run_component`] from the given local labels (the argmin when `None`).
fn run_component_from<T: Capacity>(
    problem: &PottsProblem<T>,
    comp: &Component,
    options: &ExpansionOptions,
    start: Option<Vec<u32>>,
) -> ExpansionResult<T> {
    let mut ex = Expander::new(problem, comp);
    if let Some(start) = start {
        debug_assert_eq!(start.len(), ex.labels.len());
        ex.labels = start;
    }
    ex.warm = options.warm_starts;
    let n_labels = problem.n_labels();
    let initial_energy = ex.energy();
    let mut stats = ExpansionStats {
        rounds: 0,
        moves: 0,
        skipped_moves: 0,
        warm_moves: 0,
        initial_energy,
        energies: Vec::new(),
        converged: true,
        solver_bytes: ex.heap_bytes(),
    };
    if n_labels >= 2 && !comp.edges.is_empty() {
        let mut energy = initial_energy;
        // `version` counts applied moves; `last_run[α]` is the version right after α's last
        // move, so α need not run again while it is unchanged.
        let mut version = 0u64;
        let mut last_run: Vec<Option<u64>> = vec![None; n_labels];
        let mut since_progress = 0usize;
        stats.converged = false;
        'cycles: while stats.rounds < options.max_rounds {
            stats.rounds += 1;
            for (alpha, last) in last_run.iter_mut().enumerate() {
                if *last == Some(version) {
                    stats.skipped_moves += 1;
                } else {
                    let mv = ex.run_move(alpha as u32);
                    stats.moves += 1;
                    if mv.delta < T::ZERO && mv.changed > 0 {
                        ex.apply(alpha as u32);
                        energy += mv.delta;
                        version += 1;
                    }
                    *last = Some(version);
                    stats.energies.push(energy);
                    if T::is_real_decrease(mv.delta, mv.magnitude) && mv.changed > 0 {
                        since_progress = 0;
                        continue;
                    }
                }
                since_progress += 1;
                if since_progress >= n_labels {
                    stats.converged = true;
                    break 'cycles;
                }
            }
        }
        stats.solver_bytes = ex.heap_bytes();
        stats.warm_moves = ex.warm_moves;
    }
    let energy = ex.energy();
    ExpansionResult {
        labels: ex.labels,
        energy,
        stats,
    }
}

/// The outcome of one move before it is applied.
struct Move<T> {
    /// `E(after) − E(before)`.
    delta: T,
    /// Σ of the magnitudes of the terms in `delta` (its rounding scale).
    magnitude: T,
    /// Nodes that would switch to α.
    changed: usize,
    /// The min-cut value: `E(after)` in exact arithmetic (kept for the unit tests).
    #[cfg_attr(not(test), allow(dead_code))]
    cut: T,
}

/// Solver state of one component: the move graph (topology fixed), the Potts weight of
/// every arc, the current labels.
struct Expander<'a, T> {
    problem: &'a PottsProblem<T>,
    comp: &'a Component,
    graph: Graph<T>,
    arc_w: Vec<T>,
    labels: Vec<u32>,
    /// Whether moves may start from the residual graph of the same α's last move, and up
    /// to which fraction of changed labels.
    warm: bool,
    warm_max_fraction: f64,
    /// Moves solved warm.
    warm_moves: usize,
    /// The α whose residual graph the graph holds, and the labels it was built from.
    live: Option<u32>,
    live_labels: Vec<u32>,
    /// Residual graphs of other labels' last moves.
    parked: Vec<Parked<T>>,
    /// Scratch: per-node flag and node lists of a warm start.
    flag: Vec<bool>,
    changed: Vec<u32>,
    touched: Vec<u32>,
}

/// A label's last move graph, kept for a warm start of its next move.
struct Parked<T> {
    alpha: u32,
    state: FlowState<T>,
    labels: Vec<u32>,
}

/// A warm start pays while few labels changed since the label's last move: the update
/// touches those nodes and their neighbours, a cold start touches every arc.
const WARM_MAX_CHANGED_FRACTION: f64 = 0.1;

impl<'a, T: Capacity> Expander<'a, T> {
    fn new(problem: &'a PottsProblem<T>, comp: &'a Component) -> Self {
        let graph = Graph::with_edges(comp.nodes.len(), comp.edges.iter().map(|e| (e.i, e.j)))
            .expect("a checked component has in-range, loop-free local edges");
        let mut arc_w = vec![T::ZERO; graph.n_arcs()];
        for (k, le) in comp.edges.iter().enumerate() {
            let w = problem.edges()[le.edge as usize].2;
            let a = graph.edge_forward_arc(k);
            arc_w[a] = w;
            arc_w[graph.arc_sister(a)] = w;
        }
        let labels = comp
            .nodes
            .iter()
            .map(|&v| argmin(problem.unary_row(v as usize)))
            .collect();
        Expander {
            problem,
            comp,
            graph,
            arc_w,
            labels,
            warm: true,
            warm_max_fraction: WARM_MAX_CHANGED_FRACTION,
            warm_moves: 0,
            live: None,
            live_labels: Vec::new(),
            parked: Vec::new(),
            flag: Vec::new(),
            changed: Vec::new(),
            touched: Vec::new(),
        }
    }

    fn heap_bytes(&self) -> usize {
        let u32s = self.labels.capacity()
            + self.live_labels.capacity()
            + self.changed.capacity()
            + self.touched.capacity()
            + self
                .parked
                .iter()
                .map(|p| p.labels.capacity())
                .sum::<usize>();
        self.graph.heap_bytes()
            + self.arc_w.capacity() * std::mem::size_of::<T>()
            + u32s * std::mem::size_of::<u32>()
            + self.flag.capacity()
            + self
                .parked
                .iter()
                .map(|p| p.state.heap_bytes())
                .sum::<usize>()
    }

    /// Capacity of arc `k → j` in the α-move graph under `labels` (see the module table).
    #[inline]
    fn arc_cap(labels: &[u32], alpha: u32, k: usize, j: usize, w: T) -> T {
        let (lk, lj) = (labels[k], labels[j]);
        if lk == alpha || lj == alpha {
            T::ZERO
        } else if lj == lk || k < j {
            w
        } else {
            T::ZERO
        }
    }

    /// `to_source − to_sink` of node `k` in the α-move graph under `labels`.
    fn terminal_net(&self, labels: &[u32], alpha: u32, k: usize) -> T {
        let lk = labels[k];
        if lk == alpha {
            return T::ZERO;
        }
        let row = self.row(k);
        let mut net = row[lk as usize] - row[alpha as usize];
        for a in self.graph.arc_range(k) {
            let j = self.graph.arc_head(a);
            let lj = labels[j];
            if lj == alpha || (lj != lk && k < j) {
                net += self.arc_w[a];
            }
        }
        net
    }

    /// Makes the graph hold α's last residual graph if there is one (parking the live
    /// one), and returns whether it did.
    fn bring_in(&mut self, alpha: u32) -> bool {
        if self.live == Some(alpha) {
            return true;
        }
        let parked_at = self.parked.iter().position(|p| p.alpha == alpha);
        match (self.live, parked_at) {
            (Some(live), Some(p)) => {
                let slot = &mut self.parked[p];
                self.graph.swap_state(&mut slot.state);
                std::mem::swap(&mut self.live_labels, &mut slot.labels);
                slot.alpha = live;
                self.live = Some(alpha);
                true
            }
            (Some(live), None) => {
                // First move for α: park the live graph in new storage, build α's cold.
                let mut state = self.graph.new_state();
                self.graph.swap_state(&mut state);
                self.parked.push(Parked {
                    alpha: live,
                    state,
                    labels: std::mem::take(&mut self.live_labels),
                });
                self.live = None;
                false
            }
            (None, _) => false,
        }
    }

    /// Updates α's last residual graph (now in `graph`) to the current labels and
    /// re-solves it reusing its trees; false (nothing done) if too much changed.
    fn warm_move(&mut self, alpha: u32) -> bool {
        let n = self.labels.len();
        self.changed.clear();
        for k in 0..n {
            if self.labels[k] != self.live_labels[k] {
                self.changed.push(k as u32);
            }
        }
        if self.changed.len() as f64 > self.warm_max_fraction * n as f64 {
            return false;
        }
        self.warm_moves += 1;
        self.flag.resize(n, false);
        for &k in &self.changed {
            self.flag[k as usize] = true;
        }
        // Changed nodes: every term may differ. Their neighbours: only the terms of the
        // edges to changed nodes (their own label is the same).
        self.touched.clear();
        for idx in 0..self.changed.len() {
            let k = self.changed[idx] as usize;
            let old = self.terminal_net(&self.live_labels, alpha, k);
            let new = self.terminal_net(&self.labels, alpha, k);
            if old != new {
                self.graph.add_terminal_residual(k, new - old);
            }
            for a in self.graph.arc_range(k) {
                let j = self.graph.arc_head(a);
                let w = self.arc_w[a];
                if !self.flag[j] {
                    let lj = self.labels[j];
                    if lj != alpha {
                        let pair_term = |labels: &[u32]| {
                            let lk = labels[k];
                            if lk == alpha || (lk != lj && j < k) {
                                w
                            } else {
                                T::ZERO
                            }
                        };
                        let (old, new) = (pair_term(&self.live_labels), pair_term(&self.labels));
                        if old != new {
                            self.graph.add_terminal_residual(j, new - old);
                        }
                    }
                    self.touched.push(j as u32);
                } else if j < k {
                    continue; // an edge between two changed nodes, done from j
                }
                let old = Self::arc_cap(&self.live_labels, alpha, k, j, w);
                let old_rev = Self::arc_cap(&self.live_labels, alpha, j, k, w);
                let new = Self::arc_cap(&self.labels, alpha, k, j, w);
                let new_rev = Self::arc_cap(&self.labels, alpha, j, k, w);
                if old != new || old_rev != new_rev {
                    self.graph.change_arc_pair(a, old, new, new_rev);
                }
            }
        }
        for &k in &self.changed {
            self.flag[k as usize] = false;
            self.live_labels[k as usize] = self.labels[k as usize];
        }
        // A neighbour of several changed nodes is listed several times; checking it twice
        // is harmless.
        self.graph.maxflow_warm(&self.changed, &self.touched);
        true
    }

    #[inline]
    fn row(&self, k: usize) -> &'a [T] {
        self.problem.unary_row(self.comp.nodes[k] as usize)
    }

    /// Energy of the current labels over the component.
    fn energy(&self) -> T {
        let mut e = T::ZERO;
        for (k, &l) in self.labels.iter().enumerate() {
            e += self.row(k)[l as usize];
        }
        for le in &self.comp.edges {
            if self.labels[le.i as usize] != self.labels[le.j as usize] {
                e += self.problem.edges()[le.edge as usize].2;
            }
        }
        e
    }

    /// Cuts the α-expansion graph (warm from α's last graph where that pays, else built
    /// from scratch) and evaluates the resulting move.
    fn run_move(&mut self, alpha: u32) -> Move<T> {
        let n = self.labels.len();
        let warm = self.warm && self.bring_in(alpha) && self.warm_move(alpha);
        let cut = if warm {
            // Not tracked through warm starts.
            T::ZERO
        } else {
            self.cold_cut(alpha)
        };
        self.evaluate(alpha, n, cut)
    }

    /// Builds α's move graph from scratch and cuts it; returns the cut value.
    fn cold_cut(&mut self, alpha: u32) -> T {
        {
            let (labels, arc_w, problem, nodes) =
                (&self.labels, &self.arc_w, self.problem, &self.comp.nodes);
            self.graph.refill(|k, arcs, heads, caps| {
                let lk = labels[k];
                let row = problem.unary_row(nodes[k] as usize);
                let d_alpha = row[alpha as usize];
                if lk == alpha {
                    // Fixed at α: no capacity at all, the constant D_k(α) goes to the flow.
                    caps.fill(T::ZERO);
                    return (d_alpha, d_alpha);
                }
                let mut to_source = row[lk as usize];
                for ((cap, &j), &w) in caps.iter_mut().zip(heads).zip(&arc_w[arcs]) {
                    let lj = labels[j as usize];
                    *cap = if lj == alpha {
                        to_source += w;
                        T::ZERO
                    } else if lj == lk {
                        w
                    } else if k < j as usize {
                        to_source += w;
                        w
                    } else {
                        T::ZERO
                    };
                }
                (to_source, d_alpha)
            });
        }
        let cut = self.graph.maxflow();
        self.live = Some(alpha);
        self.live_labels.clone_from(&self.labels);
        cut
    }

    /// The energy change of switching the source side of the live cut to α.
    fn evaluate(&self, alpha: u32, n: usize, cut: T) -> Move<T> {
        let mut delta = T::ZERO;
        let mut magnitude = T::ZERO;
        let mut changed = 0;
        for k in 0..n {
            let lk = self.labels[k];
            if lk == alpha || !self.graph.is_source_side(k) {
                continue;
            }
            changed += 1;
            let row = self.row(k);
            let (d_new, d_old) = (row[alpha as usize], row[lk as usize]);
            delta += d_new - d_old;
            magnitude += d_new.abs_value() + d_old.abs_value();
            for a in self.graph.arc_range(k) {
                let j = self.graph.arc_head(a);
                let lj = self.labels[j];
                let j_switches = lj != alpha && self.graph.is_source_side(j);
                if j_switches {
                    // Both end at α: counted once, from the smaller index.
                    if j < k {
                        continue;
                    }
                    if lk != lj {
                        delta -= self.arc_w[a];
                        magnitude += self.arc_w[a];
                    }
                } else {
                    // j ends at lj; k moves from lk to α.
                    let w = self.arc_w[a];
                    let was_cut = lk != lj;
                    let is_cut = lj != alpha;
                    if was_cut && !is_cut {
                        delta -= w;
                        magnitude += w;
                    } else if !was_cut && is_cut {
                        delta += w;
                        magnitude += w;
                    }
                }
            }
        }
        Move {
            delta,
            magnitude,
            changed,
            cut,
        }
    }

    /// Switches the source side of the last cut to α.
    fn apply(&mut self, alpha: u32) {
        for (k, l) in self.labels.iter_mut().enumerate() {
            if *l != alpha && self.graph.is_source_side(k) {
                *l = alpha;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tiny deterministic generator (xorshift64*) for the unit tests.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n
        }
    }

    fn random_problem(rng: &mut Rng, n: usize, m: usize, n_labels: usize) -> PottsProblem<i64> {
        let unary = (0..n * n_labels).map(|_| rng.below(20) as i64).collect();
        let edges = (0..m)
            .map(|_| {
                let i = rng.below(n as u64) as u32;
                let j = rng.below(n as u64) as u32;
                (i, j, rng.below(12) as i64)
            })
            .collect();
        PottsProblem::new(n_labels, unary, edges).unwrap()
    }

    #[test]
    fn every_cut_value_is_the_energy_after_the_move() {
        // The construction is exact: min-cut value = E(best α-expansion), for every move,
        // including rejected ones (then it equals the current energy).
        let mut rng = Rng(0x1234_5678_9abc_def1);
        for _ in 0..300 {
            let n = 2 + rng.below(30) as usize;
            let m = rng.below(4 * n as u64) as usize;
            let n_labels = 2 + rng.below(3) as usize;
            let p = random_problem(&mut rng, n, m, n_labels);
            let whole = Component::whole(&p);
            let mut ex = Expander::new(&p, &whole);
            ex.warm = false; // the cut value is tracked by cold solves only
            for round in 0..3 {
                for alpha in 0..p.n_labels() as u32 {
                    let before = ex.energy();
                    let mv = ex.run_move(alpha);
                    if mv.delta < 0 {
                        ex.apply(alpha);
                    }
                    let after = ex.energy();
                    assert_eq!(mv.cut, before + mv.delta, "round {round} α {alpha}");
                    assert_eq!(after, before + mv.delta.min(0));
                    assert!(mv.delta <= 0);
                    // Smallest source side: a move that cannot lower E switches nobody.
                    if mv.delta == 0 {
                        assert_eq!(mv.changed, 0);
                    }
                }
            }
        }
    }

    #[test]
    fn warm_starts_give_the_cold_cuts() {
        // The smallest min-cut source side is unique, so a move re-solved from the same
        // label's previous residual graph must switch exactly the nodes a cold solve does.
        let mut rng = Rng(0x0bad_f00d_1234_5678);
        let (mut moves, mut total_warm) = (0, 0);
        for case in 0..300 {
            let n = 2 + rng.below(60) as usize;
            let m = rng.below(5 * n as u64) as usize;
            let n_labels = 2 + rng.below(4) as usize;
            let p = random_problem(&mut rng, n, m, n_labels);
            let whole = Component::whole(&p);
            let mut cold = Expander::new(&p, &whole);
            cold.warm = false;
            let mut warm = Expander::new(&p, &whole);
            warm.warm_max_fraction = 1.0;
            for round in 0..4 {
                for alpha in 0..n_labels as u32 {
                    let a = cold.run_move(alpha);
                    let b = warm.run_move(alpha);
                    moves += 1;
                    assert_eq!(
                        (a.delta, a.changed),
                        (b.delta, b.changed),
                        "case {case} round {round} α {alpha}"
                    );
                    let switch: Vec<bool> = (0..n)
                        .map(|k| cold.graph.is_source_side(k) && cold.labels[k] != alpha)
                        .collect();
                    let switch_w: Vec<bool> = (0..n)
                        .map(|k| warm.graph.is_source_side(k) && warm.labels[k] != alpha)
                        .collect();
                    assert_eq!(switch, switch_w, "case {case} round {round} α {alpha}");
                    if a.delta < 0 {
                        cold.apply(alpha);
                        warm.apply(alpha);
                    }
                    // Perturb labels between moves so warm starts see real changes.
                    if rng.below(3) == 0 {
                        let k = rng.below(n as u64) as usize;
                        let l = rng.below(n_labels as u64) as u32;
                        cold.labels[k] = l;
                        warm.labels[k] = l;
                    }
                }
            }
            total_warm += warm.warm_moves;
        }
        // Every move after a label's first is warm here.
        assert!(total_warm > moves / 2, "{total_warm} warm of {moves}");
    }

    #[test]
    fn single_label_and_edgeless_problems() {
        let p = PottsProblem::new(1, vec![3.0f32, 1.0], vec![(0, 1, 2.0)]).unwrap();
        let r = expand(&p);
        assert_eq!(r.labels, vec![0, 0]);
        assert_eq!(r.energy, 4.0);
        let p = PottsProblem::new(2, vec![3i32, 1, 0, 5], vec![]).unwrap();
        let s = solve(&p);
        assert_eq!(s.labels, vec![1, 0]);
        assert_eq!(s.stats.isolated_nodes, 2);
        assert!(s.stats.components.is_empty());
    }

    #[test]
    fn smoothing_flips_a_weak_node() {
        // Node 1 prefers label 1 by 1, but its two neighbours pull with weight 5 each.
        let p =
            PottsProblem::new(2, vec![0i64, 9, 1, 0, 0, 9], vec![(0, 1, 5), (1, 2, 5)]).unwrap();
        let r = expand(&p);
        assert_eq!(r.labels, vec![0, 0, 0]);
        assert_eq!(r.energy, 1);
        assert_eq!(r.stats.initial_energy, 10);
        assert!(r.stats.converged);
    }

    #[test]
    fn invalid_problems_are_errors() {
        assert_eq!(
            PottsProblem::<f64>::new(0, vec![], vec![]),
            Err(MaxflowError::NoLabels)
        );
        assert!(matches!(
            PottsProblem::new(2, vec![0.0f64; 3], vec![]),
            Err(MaxflowError::UnaryShape {
                len: 3,
                n_labels: 2
            })
        ));
        assert!(matches!(
            PottsProblem::new(2, vec![0.0, f64::NAN], vec![]),
            Err(MaxflowError::NonFiniteUnary {
                node: 0,
                label: 1,
                ..
            })
        ));
        assert!(matches!(
            PottsProblem::new(1, vec![0.0f64; 2], vec![(0, 2, 1.0)]),
            Err(MaxflowError::EdgeNodeOutOfRange {
                edge: 0,
                node: 2,
                ..
            })
        ));
        assert!(matches!(
            PottsProblem::new(1, vec![0.0f64; 2], vec![(0, 1, -1.0)]),
            Err(MaxflowError::BadWeight { edge: 0, .. })
        ));
        let p = PottsProblem::new(2, vec![0i64; 4], vec![(0, 1, 1)]).unwrap();
        assert!(p.energy(&[0]).is_err());
        assert!(p.energy(&[0, 2]).is_err());
        let alien = Component {
            nodes: vec![0, 5],
            edges: vec![],
        };
        assert!(solve_component(&p, &alien).is_err());
        let swapped = Component {
            nodes: vec![1, 0],
            edges: vec![crate::maxflow::LocalEdge {
                i: 0,
                j: 1,
                edge: 0,
            }],
        };
        assert!(matches!(
            solve_component(&p, &swapped),
            Err(MaxflowError::ComponentEdgeMismatch {
                edge: 0,
                gi: 1,
                gj: 0,
                i: 0,
                j: 1
            })
        ));
    }
}
