//! The `explorer.v1` protocol. The `.proto` files and their code generation land with the
//! protocol issue; until then this crate exports nothing.
