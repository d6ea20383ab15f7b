//! The status of an oversized request. tonic refuses a message above the decoding limit with
//! OUT_OF_RANGE; gRPC's status-code guide (and this protocol) say RESOURCE_EXHAUSTED for a
//! message larger than the configured maximum, so a layer over every route rewrites that one
//! status, and nothing else.

use http::Response;
use tonic::{Code, Status};

/// The start of tonic's message for a request above the decoding limit.
const TOO_LARGE: &str = "Error, decoded message length too large";

/// Rewrites a trailers-only OUT_OF_RANGE "message too large" reply into RESOURCE_EXHAUSTED
/// with the same message.
pub fn resource_exhausted_when_too_large<B>(mut response: Response<B>) -> Response<B> {
    let headers = response.headers_mut();
    if let Some(status) = Status::from_header_map(headers) {
        if status.code() == Code::OutOfRange && status.message().starts_with(TOO_LARGE) {
            let rewritten = Status::new(Code::ResourceExhausted, status.message());
            // Writing two ASCII headers into a map cannot fail; if it did, the original status
            // would stand, which is still an error reply.
            let _ = rewritten.add_header(headers);
        }
    }
    response
}

/// The same rewrite for a status seen inside a stream.
pub fn rewrite_status(status: Status) -> Status {
    if status.code() == Code::OutOfRange && status.message().starts_with(TOO_LARGE) {
        Status::new(Code::ResourceExhausted, status.message())
    } else {
        status
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_size_error_is_rewritten() {
        let mut r = Response::new(());
        Status::out_of_range(format!("{TOO_LARGE}: found 9 bytes, the limit is: 4 bytes"))
            .add_header(r.headers_mut())
            .unwrap();
        let r = resource_exhausted_when_too_large(r);
        let s = Status::from_header_map(r.headers()).unwrap();
        assert_eq!(s.code(), Code::ResourceExhausted);
        assert!(s.message().contains("the limit is: 4 bytes"));

        let mut other = Response::new(());
        Status::out_of_range("something else")
            .add_header(other.headers_mut())
            .unwrap();
        let other = resource_exhausted_when_too_large(other);
        assert_eq!(
            Status::from_header_map(other.headers()).unwrap().code(),
            Code::OutOfRange
        );
        assert_eq!(
            rewrite_status(Status::out_of_range(TOO_LARGE)).code(),
            Code::ResourceExhausted
        );
    }
}
