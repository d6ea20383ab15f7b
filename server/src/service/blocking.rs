//! Work that leaves the async runtime's core threads for its blocking pool.

use super::status::ServiceError;

/// Runs `work` on the runtime's blocking pool, away from the threads that serve every other
/// call (and health): creating or restoring an episode, drawing a frame, stepping a long batch
/// are work whose cost the request decides.
pub async fn off_runtime<T: Send + 'static>(
    work: impl FnOnce() -> Result<T, ServiceError> + Send + 'static,
) -> Result<T, ServiceError> {
    tokio::task::spawn_blocking(work)
        .await
        .map_err(|_| ServiceError::Internal("a worker stopped without an answer".into()))?
}

/// The machine's cores, read once: how wide a long batch is split, and how large the blocking
/// pool is.
pub fn cores() -> usize {
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}
