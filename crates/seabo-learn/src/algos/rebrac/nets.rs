//! The networks of ReBRAC: their indices in the agent's arrays and their names in exported
//! tensors.

/// Index of each network.
pub(crate) const ACTOR: usize = 0;
pub(crate) const Q1: usize = 1;
pub(crate) const Q2: usize = 2;
/// Names of the networks in exported tensors.
pub(crate) const NAMES: [&str; 3] = ["actor", "q1", "q2"];
