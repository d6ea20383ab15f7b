//! The codec of every `explorer.v1` method: prost's, except that
//! - a message that does not decode (random bytes, a string field that is not UTF-8) is
//!   INVALID_ARGUMENT, as the protocol's error model says, instead of the INTERNAL that
//!   tonic-prost gives it: the sender sent something that is not the message, which is the
//!   caller's error, not the receiver's;
//! - a message is decoded from its bytes as one slice (docs/results/benchmarks.md, "ids and
//!   their table, and the decoder").

use std::marker::PhantomData;

use prost::bytes::Buf;
use prost::Message;
use tonic::codec::{BufferSettings, Codec, DecodeBuf, Decoder};
use tonic::{Code, Status};
use tonic_prost::{ProstCodec, ProstEncoder};

/// The codec (`tonic_prost_build::Builder::codec_path`).
#[derive(Debug, Clone, Copy)]
pub struct ExplorerCodec<T, U>(PhantomData<(T, U)>);

impl<T, U> Default for ExplorerCodec<T, U> {
    fn default() -> Self {
        ExplorerCodec(PhantomData)
    }
}

impl<T, U> Codec for ExplorerCodec<T, U>
where
    T: Message + Send + 'static,
    U: Message + Default + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ProstEncoder<T>;
    type Decoder = ExplorerDecoder<U>;

    fn encoder(&mut self) -> Self::Encoder {
        ProstCodec::<T, U>::raw_encoder(BufferSettings::default())
    }

    fn decoder(&mut self) -> Self::Decoder {
        ExplorerDecoder(PhantomData)
    }
}

/// prost's decoding with the decode error as INVALID_ARGUMENT.
#[derive(Debug)]
pub struct ExplorerDecoder<U>(PhantomData<U>);

/// The status of a message that does not decode.
pub fn undecodable(error: &prost::DecodeError) -> Status {
    Status::new(
        Code::InvalidArgument,
        format!(
            "the message does not decode as its explorer.v1 type ({error}): allowed only a valid encoding of the request message"
        ),
    )
}

impl<U: Message + Default> Decoder for ExplorerDecoder<U> {
    type Item = U;
    type Error = Status;

    /// Decodes from the message's bytes as one slice (taken from tonic's buffer without a
    /// copy): prost reads a packed field element by element, and through tonic's buffer
    /// type each read was a call of its own.
    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<U>, Status> {
        let bytes = buf.copy_to_bytes(buf.remaining());
        U::decode(&bytes[..]).map(Some).map_err(|e| undecodable(&e))
    }

    fn buffer_settings(&self) -> BufferSettings {
        BufferSettings::default()
    }
}
