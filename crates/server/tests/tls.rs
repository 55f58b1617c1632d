//! The relay over TLS with a certificate this test makes (rcgen): a call over
//! `wss://` trusting it with `ca`, the token in a header, and the refusals
//! (an untrusted certificate, plain `ws://` to the TLS port).

mod common;

use client::{ClientError, connect};
use common::*;
use server::token::{Claims, Role, mint, unix_now};
use server::{Config, Relay};
use std::path::PathBuf;
use std::sync::Arc;

/// A self-signed certificate for localhost and 127.0.0.1, as PEM files in a fresh folder.
fn certificate(name: &str) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("salam-tls-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ck =
        rcgen::generate_simple_self_signed(vec!["localhost".to_string(), "127.0.0.1".to_string()]).unwrap();
    let (cert, key) = (dir.join("cert.pem"), dir.join("key.pem"));
    std::fs::write(&cert, ck.cert.pem()).unwrap();
    std::fs::write(&key, ck.signing_key.serialize_pem()).unwrap();
    (cert, key)
}

#[tokio::test]
async fn a_call_over_wss_with_a_self_made_certificate() {
    let (cert, key) = certificate("call");
    let secret = b"tls-secret".to_vec();
    let relay = Arc::new(Relay::new(Config { secret: Some(secret.clone()), ..Config::default() }));
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let tls = server::tls::server_config(&cert, &key).unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(server::serve_tls(listener, tls, relay.clone(), async move {
        let _ = stopped.await;
    }));
    let tok = |role| mint(&secret, &Claims { room: "r".into(), role, exp: unix_now() + 600 }).unwrap();
    let wss = |host: &str, role| {
        let mut t = target(addr, "r", role);
        t.server = format!("wss://{host}:{}", addr.port());
        t.token = Some(tok(role));
        t.ca = Some(cert.clone());
        t
    };
    // The token is not in the URL the client builds.
    assert!(!wss("localhost", Role::View).url().unwrap().contains("token"));
    let mut viewer = connect(&wss("localhost", Role::View)).await.unwrap();
    welcome(&mut viewer).await;
    let mut publisher = connect(&wss("127.0.0.1", Role::Publish)).await.unwrap();
    welcome(&mut publisher).await;
    let sent: Vec<_> =
        [header()].into_iter().chain((0..30).map(|i| frame(i, i % 10 == 0, 24))).chain([END]).collect();
    for p in &sent {
        send(&mut publisher, p).await;
    }
    let want: Vec<Vec<u8>> = sent.iter().map(|p| p.encode()).collect();
    assert_eq!(collect_until_end(&mut viewer).await, want);

    // Without the certificate as a root the client refuses the relay.
    let mut untrusted = wss("localhost", Role::View);
    untrusted.ca = None;
    assert!(connect(&untrusted).await.is_err());
    let (other, _) = certificate("other");
    untrusted.ca = Some(other);
    match connect(&untrusted).await {
        Err(ClientError::Ws(e)) => assert!(e.to_string().to_lowercase().contains("certificate"), "{e}"),
        other => panic!("expected a certificate error, got {:?}", other.map(|_| ())),
    }
    // Plain ws:// to the TLS port is no websocket.
    let mut plain = target(addr, "r", Role::View);
    plain.token = Some(tok(Role::View));
    assert!(connect(&plain).await.is_err());
    // And the relay still serves its call.
    let (code, _) = {
        stop.send(()).unwrap();
        closed(&mut viewer).await
    };
    assert_eq!(code, Some(1001));
    task.await.unwrap().unwrap();
}

#[test]
fn bad_pem_files_are_one_line_errors() {
    let (cert, key) = certificate("bad");
    let e = server::tls::server_config(&key, &key).unwrap_err().to_string();
    assert!(e.contains("key.pem") && e.contains("CERTIFICATE"), "{e}");
    let e = server::tls::server_config(&cert, &cert).unwrap_err().to_string();
    assert!(e.contains("cert.pem") && e.contains("private key"), "{e}");
    let e =
        client::tls::client_config(Some(std::path::Path::new("/nonexistent.pem"))).unwrap_err().to_string();
    assert!(e.contains("/nonexistent.pem") && !e.contains('\n'), "{e}");
}
