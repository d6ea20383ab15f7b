//! Calls with raw message bytes: what a client that is not ours (or is broken) may send.

use prost::bytes::{Buf, BufMut, Bytes};
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::transport::Channel;
use tonic::Status;

/// A codec that sends and receives the message bytes as they are.
#[derive(Debug, Clone, Copy, Default)]
pub struct RawCodec;

/// The encoder and decoder of [`RawCodec`].
#[derive(Debug, Clone, Copy, Default)]
pub struct RawBytes;

impl Encoder for RawBytes {
    type Item = Bytes;
    type Error = Status;

    fn encode(&mut self, item: Bytes, dst: &mut EncodeBuf<'_>) -> Result<(), Status> {
        dst.put(item);
        Ok(())
    }
}

impl Decoder for RawBytes {
    type Item = Bytes;
    type Error = Status;

    fn decode(&mut self, src: &mut DecodeBuf<'_>) -> Result<Option<Bytes>, Status> {
        Ok(Some(src.copy_to_bytes(src.remaining())))
    }
}

impl Codec for RawCodec {
    type Encode = Bytes;
    type Decode = Bytes;
    type Encoder = RawBytes;
    type Decoder = RawBytes;

    fn encoder(&mut self) -> RawBytes {
        RawBytes
    }

    fn decoder(&mut self) -> RawBytes {
        RawBytes
    }
}

/// The path of method `name` of `explorer.v1.Explorer`.
fn path(name: &str) -> http::uri::PathAndQuery {
    http::uri::PathAndQuery::try_from(format!("/explorer.v1.Explorer/{name}"))
        .expect("a method path")
}

/// Unary call `method` with `bytes` as the request message.
pub async fn raw_unary(channel: Channel, method: &str, bytes: Bytes) -> Result<Bytes, Status> {
    let mut grpc = tonic::client::Grpc::new(channel);
    grpc.ready()
        .await
        .map_err(|e| Status::unavailable(e.to_string()))?;
    grpc.unary(tonic::Request::new(bytes), path(method), RawCodec)
        .await
        .map(tonic::Response::into_inner)
}

/// A StreamSteps call that sends `messages` as raw request messages and collects every reply
/// until the stream ends; the error, if it ended with one.
pub async fn raw_stream(channel: Channel, messages: Vec<Bytes>) -> (Vec<Bytes>, Option<Status>) {
    let mut grpc = tonic::client::Grpc::new(channel);
    if let Err(e) = grpc.ready().await {
        return (Vec::new(), Some(Status::unavailable(e.to_string())));
    }
    let requests = tokio_stream::iter(messages);
    let mut replies = match grpc
        .streaming(tonic::Request::new(requests), path("StreamSteps"), RawCodec)
        .await
    {
        Ok(r) => r.into_inner(),
        Err(status) => return (Vec::new(), Some(status)),
    };
    let mut out = Vec::new();
    loop {
        match replies.message().await {
            Ok(Some(reply)) => out.push(reply),
            Ok(None) => return (out, None),
            Err(status) => return (out, Some(status)),
        }
    }
}
