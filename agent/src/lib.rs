//! The learning agent of AGENT.md lands with its own issue; until then this crate exports
//! nothing.
