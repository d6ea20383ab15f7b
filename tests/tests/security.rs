//! Health, reflection, TLS and bearer-token authentication.

use explorer_server::service::{ServerConfig, TlsPem};
use explorer_tests::*;
use pb::explorer_client::ExplorerClient;
use tokio_stream::StreamExt;
use tonic::metadata::MetadataValue;
use tonic::transport::Channel;
use tonic::{Code, Request};
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;
use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
use tonic_reflection::pb::v1::ServerReflectionRequest;

async fn health(channel: Channel, service: &str) -> Result<ServingStatus, tonic::Status> {
    let r = HealthClient::new(channel)
        .check(HealthCheckRequest {
            service: service.into(),
        })
        .await?;
    Ok(r.into_inner().status())
}

async fn reflect(
    channel: Channel,
    token: Option<&str>,
    request: MessageRequest,
) -> Result<MessageResponse, tonic::Status> {
    let mut req = Request::new(tokio_stream::iter(vec![ServerReflectionRequest {
        host: String::new(),
        message_request: Some(request),
    }]));
    if let Some(t) = token {
        req.metadata_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
    }
    let mut replies = ServerReflectionClient::new(channel)
        .server_reflection_info(req)
        .await?
        .into_inner();
    let reply = replies.next().await.expect("a reply")?;
    Ok(reply.message_response.expect("a response"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_reflection_list_every_method() {
    use prost::Message;
    let server = TestServer::start_default().await;
    let channel = server.channel().await;
    assert_eq!(
        health(channel.clone(), "").await.unwrap(),
        ServingStatus::Serving
    );
    assert_eq!(
        health(channel.clone(), "explorer.v1.Explorer")
            .await
            .unwrap(),
        ServingStatus::Serving
    );
    let services = match reflect(
        channel.clone(),
        None,
        MessageRequest::ListServices(String::new()),
    )
    .await
    .unwrap()
    {
        MessageResponse::ListServicesResponse(l) => {
            l.service.into_iter().map(|s| s.name).collect::<Vec<_>>()
        }
        other => panic!("{other:?}"),
    };
    for name in [
        "explorer.v1.Explorer",
        "grpc.health.v1.Health",
        "grpc.reflection.v1.ServerReflection",
    ] {
        assert!(services.iter().any(|s| s == name), "{name} in {services:?}");
    }
    let files = match reflect(
        channel,
        None,
        MessageRequest::FileContainingSymbol("explorer.v1.Explorer".into()),
    )
    .await
    .unwrap()
    {
        MessageResponse::FileDescriptorResponse(f) => f.file_descriptor_proto,
        other => panic!("{other:?}"),
    };
    // The older v1alpha service (which some grpcurl versions ask first) answers too.
    let alpha = tonic_reflection::pb::v1alpha::server_reflection_client::ServerReflectionClient::new(
        server.channel().await,
    )
    .server_reflection_info(tokio_stream::iter(vec![
        tonic_reflection::pb::v1alpha::ServerReflectionRequest {
            host: String::new(),
            message_request: Some(
                tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest::ListServices(
                    String::new(),
                ),
            ),
        },
    ]))
    .await
    .unwrap()
    .into_inner()
    .next()
    .await
    .expect("a reply")
    .unwrap();
    match alpha.message_response {
        Some(tonic_reflection::pb::v1alpha::server_reflection_response::MessageResponse::ListServicesResponse(l)) => {
            assert!(l.service.iter().any(|s| s.name == "explorer.v1.Explorer"))
        }
        other => panic!("{other:?}"),
    }
    let file = prost_types::FileDescriptorProto::decode(files[0].as_slice()).unwrap();
    assert_eq!(file.package(), "explorer.v1");
    let methods: Vec<&str> = file.service[0].method.iter().map(|m| m.name()).collect();
    assert_eq!(methods, explorer_server::service::METHODS);
    server.stop().await.unwrap();
}

fn authed<T>(message: T, token: &str) -> Request<T> {
    let mut r = Request::new(message);
    r.metadata_mut().insert(
        "authorization",
        MetadataValue::try_from(format!("Bearer {token}")).unwrap(),
    );
    r
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_with_a_bearer_token() {
    let (cert, key) = self_signed();
    let token = "a-long-random-token";
    let server = TestServer::start(ServerConfig {
        tls: Some(TlsPem {
            cert: cert.clone().into_bytes(),
            key: key.into_bytes(),
        }),
        auth_token: Some(token.into()),
        ..ServerConfig::default()
    })
    .await;
    // Plaintext to a TLS server fails.
    let plain = server.endpoint().connect().await;
    if let Ok(channel) = plain {
        let e = ExplorerClient::new(channel)
            .get_server_info(pb::GetServerInfoRequest {})
            .await
            .unwrap_err();
        assert_ne!(e.code(), Code::Ok);
    }
    let channel = server.tls_channel(&cert).await.expect("TLS connects");
    // Health needs no token.
    assert_eq!(
        health(channel.clone(), "").await.unwrap(),
        ServingStatus::Serving
    );
    let mut c = ExplorerClient::new(channel.clone());
    let e = c
        .get_server_info(pb::GetServerInfoRequest {})
        .await
        .unwrap_err();
    assert_status(
        &e,
        Code::Unauthenticated,
        None,
        "missing `authorization: Bearer <token>`",
    );
    let e = c
        .get_server_info(authed(pb::GetServerInfoRequest {}, "wrong"))
        .await
        .unwrap_err();
    assert_status(&e, Code::Unauthenticated, None, "wrong bearer token");
    let e = c
        .create_episode(authed(create(1, 10), &format!("{token}x")))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    let info = c
        .get_server_info(authed(pb::GetServerInfoRequest {}, token))
        .await
        .unwrap()
        .into_inner();
    assert!(info.capabilities.iter().any(|c| c == "auth"));
    assert!(info.capabilities.iter().any(|c| c == "tls"));
    let reply = c
        .create_episode(authed(create(1, 10), token))
        .await
        .unwrap()
        .into_inner();
    let id = reply.episode.unwrap().episode_id;
    c.step(authed(step(&id, [0.1, 0.2]), token)).await.unwrap();
    // Streams and reflection need the token too.
    let e = c
        .stream_steps(tokio_stream::iter(Vec::<pb::StreamStepsRequest>::new()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    let e = reflect(
        channel.clone(),
        None,
        MessageRequest::ListServices(String::new()),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    reflect(
        channel,
        Some(token),
        MessageRequest::ListServices(String::new()),
    )
    .await
    .unwrap();
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_does_not_trust_the_certificate_is_refused() {
    let (cert, key) = self_signed();
    let (other_cert, _) = self_signed();
    let server = TestServer::start(ServerConfig {
        tls: Some(TlsPem {
            cert: cert.into_bytes(),
            key: key.into_bytes(),
        }),
        ..ServerConfig::default()
    })
    .await;
    let refused = match server.tls_channel(&other_cert).await {
        Err(_) => true,
        Ok(channel) => ExplorerClient::new(channel)
            .get_server_info(pb::GetServerInfoRequest {})
            .await
            .is_err(),
    };
    assert!(refused);
    server.stop().await.unwrap();
}
