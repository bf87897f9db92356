//! Integration tests of netlyap-check, one binary, modules by topic.
mod it {
    /// The built binary's output contract.
    pub mod cli;
    /// Problem and certificate fixtures, a test-only tree search, and helpers.
    pub mod fixtures;
    /// Each defect yields its exact INVALID message.
    pub mod invalid;
    /// Malformed problems and certificates: exit 2, one clear line, no panic.
    pub mod malformed;
    /// Replay speed on a large synthetic tree.
    pub mod perf;
    /// Valid certificates in every mode, quadratic and neural.
    pub mod valid;
}
