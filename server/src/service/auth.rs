//! Bearer-token authentication: with a token configured, every call of the Explorer and
//! reflection services must carry `authorization: Bearer <token>`; grpc.health.v1 is exempt
//! (it is served without this interceptor) so that probes need no secret.

use std::sync::Arc;

use tonic::service::Interceptor;
use tonic::{Request, Status};

use super::status::ServiceError;

/// The interceptor; without a token it lets every call through.
#[derive(Clone, Default)]
pub struct BearerAuth {
    token: Option<Arc<[u8]>>,
}

impl std::fmt::Debug for BearerAuth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print the secret.
        f.debug_struct("BearerAuth")
            .field("enabled", &self.token.is_some())
            .finish()
    }
}

impl BearerAuth {
    /// Requires `token` on every call (`None`: no authentication).
    pub fn new(token: Option<String>) -> BearerAuth {
        BearerAuth {
            token: token.map(|t| Arc::from(t.into_bytes())),
        }
    }

    /// Checks the metadata of a call.
    pub fn check(&self, metadata: &tonic::metadata::MetadataMap) -> Result<(), ServiceError> {
        let Some(token) = &self.token else {
            return Ok(());
        };
        let value = metadata
            .get("authorization")
            .ok_or(ServiceError::Unauthenticated(
                "missing `authorization: Bearer <token>` metadata",
            ))?;
        let presented =
            value
                .as_bytes()
                .strip_prefix(b"Bearer ")
                .ok_or(ServiceError::Unauthenticated(
                    "the `authorization` metadata must be `Bearer <token>`",
                ))?;
        if constant_time_eq(presented, token) {
            Ok(())
        } else {
            Err(ServiceError::Unauthenticated("wrong bearer token"))
        }
    }
}

impl Interceptor for BearerAuth {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        self.check(request.metadata())?;
        Ok(request)
    }
}

/// Compares in time that depends on the lengths only, not on where the bytes differ.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::metadata::MetadataMap;

    fn with(value: &str) -> MetadataMap {
        let mut m = MetadataMap::new();
        m.insert("authorization", value.parse().unwrap());
        m
    }

    #[test]
    fn tokens() {
        let auth = BearerAuth::new(Some("s3cret".into()));
        assert!(auth.check(&with("Bearer s3cret")).is_ok());
        for bad in ["Bearer s3cres", "Bearer s3cret2", "s3cret", "Basic s3cret"] {
            assert!(
                matches!(
                    auth.check(&with(bad)),
                    Err(ServiceError::Unauthenticated(_))
                ),
                "{bad}"
            );
        }
        assert!(auth.check(&MetadataMap::new()).is_err());
        assert!(BearerAuth::new(None).check(&MetadataMap::new()).is_ok());
        assert!(!format!("{auth:?}").contains("s3cret"));
    }
}
