//! StreamSteps: one bidirectional stream of Step, Reset, Observe and StepBatch requests.
//! A task per stream executes the requests one after another in arrival order and sends one
//! reply per request, so replies come back in request order however many the client
//! pipelines. A failed request gets an `Error` reply and the stream goes on; the stream ends
//! when the client closes its side, on a transport error, or with UNAVAILABLE when the
//! server drains.

use std::sync::Arc;
use std::time::Instant;

use explorer_proto::v1 as pb;
use pb::stream_steps_request::Request as In;
use pb::stream_steps_response::Response as Out;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Streaming;
use tracing::Instrument;

use super::batch::step_batch;
use super::explorer::{Shared, StepStream};
use super::oversize::rewrite_status;
use super::status::ServiceError;

/// Replies buffered per stream before the server stops reading requests (back-pressure for a
/// client that sends without reading).
const REPLY_BUFFER: usize = 64;

/// Starts the task that serves one stream and returns its replies.
pub fn serve(shared: Arc<Shared>, mut requests: Streaming<pb::StreamStepsRequest>) -> StepStream {
    let (tx, rx) = mpsc::channel(REPLY_BUFFER);
    let mut draining = shared.draining.clone();
    let span = tracing::debug_span!("stream");
    tokio::spawn(
        async move {
            loop {
                let next = tokio::select! {
                    biased;
                    () = drained(&mut draining) => {
                        let _ = tx.send(Err(ServiceError::Draining.into())).await;
                        return;
                    }
                    next = requests.message() => next,
                };
                let request = match next {
                    Ok(Some(request)) => request,
                    // The client closed its side: every request has been answered.
                    Ok(None) => return,
                    Err(status) => {
                        // An oversized or undecodable request: the stream ends with its
                        // status (the client may already be gone, then nobody reads it).
                        tracing::debug!(%status, "stream ended by a request error");
                        let _ = tx.send(Err(rewrite_status(status))).await;
                        return;
                    }
                };
                let reply = answer(&shared, request).await;
                if tx.send(Ok(reply)).await.is_err() {
                    return; // The client went away.
                }
            }
        }
        .instrument(span),
    );
    Box::pin(ReceiverStream::new(rx)) as StepStream
}

/// Completes once the server drains.
pub(super) async fn drained(draining: &mut tokio::sync::watch::Receiver<bool>) {
    // An error means the sender is gone, which only happens once the server has stopped.
    let _ = draining.wait_for(|d| *d).await;
}

/// The reply to one request of the stream.
async fn answer(shared: &Shared, request: pb::StreamStepsRequest) -> pb::StreamStepsResponse {
    let start = Instant::now();
    let tag = request.tag;
    let (result, steps): (Result<Out, ServiceError>, u64) = match request.request {
        None => (
            Err(ServiceError::invalid(
                "request",
                "is not set: allowed one of step, reset, observe, step_batch",
            )),
            0,
        ),
        Some(In::Step(r)) => {
            let span = tracing::debug_span!("stream_step", episode_id = %r.episode_id);
            let result = span.in_scope(|| shared.step(r, "step."));
            let steps = u64::from(result.is_ok());
            (result.map(Out::Step), steps)
        }
        Some(In::Reset(r)) => (shared.reset(r, "reset.").map(Out::Reset), 0),
        Some(In::Observe(r)) => (shared.observe(r, "observe.").map(Out::Observe), 0),
        Some(In::StepBatch(r)) => {
            match step_batch(
                Arc::clone(&shared.registry),
                r,
                shared.limits.max_batch,
                "step_batch.",
            )
            .await
            {
                Ok((response, steps)) => (Ok(Out::StepBatch(response)), steps),
                Err(e) => (Err(e), 0),
            }
        }
    };
    let code = result
        .as_ref()
        .map_or_else(|e| e.code(), |_| tonic::Code::Ok);
    shared
        .metrics
        .record_call("StreamSteps", start.elapsed(), code);
    shared.metrics.record_steps("StreamSteps", steps);
    pb::StreamStepsResponse {
        tag,
        response: Some(result.unwrap_or_else(|e| {
            tracing::debug!(error = %e, tag, "stream request failed");
            Out::Error(e.to_proto())
        })),
    }
}
