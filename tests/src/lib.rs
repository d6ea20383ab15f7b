//! Shared helpers for the end-to-end tests (spawn a server, connect a client). The network
//! tests land with the protocol issue; the model's own tests live in `server/`.
