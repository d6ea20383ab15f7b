//! The `explorer.v1` protocol: the code generated from `proto/explorer/v1/explorer.proto`
//! (messages, the `Explorer` client and server), and the encoded file descriptor set for
//! server reflection, and [`convert`]: the one place where the messages meet the model's types
//! (`explorer_model`). Server, agent and tests all depend on this one crate.

pub mod codec;
pub mod convert;

/// The `explorer.v1` package.
pub mod v1 {
    #![allow(missing_docs, missing_debug_implementations, clippy::all)]
    tonic::include_proto!("explorer.v1");

    /// The encoded `FileDescriptorSet` of `explorer.v1`, for `tonic-reflection`.
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        tonic::include_file_descriptor_set!("explorer_v1_descriptor");
}

/// The protocol version this crate speaks, as reported by `GetServerInfo`.
pub const PROTOCOL_VERSION: &str = "explorer.v1";
