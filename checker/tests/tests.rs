//! Integration tests of netlyap-check, one binary, modules by topic.
mod it {
    /// The built binary's output contract.
    pub mod cli;
    /// The resource contract as properties over growing inputs.
    pub mod contract;
    /// Problem and certificate fixtures, a test-only tree search, and helpers.
    pub mod fixtures;
    /// The checker under hostile input: every limit answered with one line naming it.
    pub mod hostile;
    /// Each defect yields its exact INVALID message.
    pub mod invalid;
    /// Malformed problems and certificates: exit 2, one clear line, no panic.
    pub mod malformed;
    /// Tree networks of 1000 two-state nodes: the sparse network LMI at full size.
    pub mod network;
    /// Replay speed on a large synthetic tree.
    pub mod perf;
    /// Format version 2: `O`, `TB`, `HB` leaves and a piece's basis, true and false side by side.
    pub mod v2;
    /// Valid certificates in every mode, quadratic and neural.
    pub mod valid;
}
