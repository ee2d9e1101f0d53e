//! The contract of a cost, shared by whoever computes one (analysis, the plants' own costs, the
//! campaign) and GP, which minimises it: a cost is a plain number, lower is better, and a bad
//! value (a non-finite output, a rejected or invalid run) costs [`BAD_COST`]. Imports nothing of
//! ours, so GP and the cost side agree on it without knowing each other.

/// The cost of a bad value: huge in the minimising sense (OpenMLC's `badvalue`), so a bad
/// individual ranks last whatever the goal.
pub const BAD_COST: f64 = 1e36;
