//! TLS on loopback: a throwaway CA and router certificate made at test time; a client trusting
//! that CA receives a message, and one trusting another CA is refused.

use std::path::Path;

use lac_transport::{Inbox, TransportConfig, TransportError, free_loopback_port, open};
use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};

use crate::common::{PATIENCE, await_matching, open_within};
use crate::refusals::TempFile;

/// A CA: its certificate (PEM) and an issuer to sign with.
fn ca(name: &str) -> (String, Issuer<'static, KeyPair>) {
    let mut params = CertificateParams::new(Vec::new()).expect("CA params");
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params
        .distinguished_name
        .push(rcgen::DnType::CommonName, name);
    let key = KeyPair::generate().expect("CA key");
    let cert = params.self_signed(&key).expect("CA certificate");
    (cert.pem(), Issuer::new(params, key))
}

/// One config file for both roles (the layout of `configs/zenoh/tls.json5`), with its
/// certificate files beside it.
fn tls_config(dir: &Path, port: u16, root_ca: &str, cert: &str, key: &str) -> String {
    std::fs::write(dir.join("ca.pem"), root_ca).expect("write CA");
    std::fs::write(dir.join("router-cert.pem"), cert).expect("write cert");
    std::fs::write(dir.join("router-key.pem"), key).expect("write key");
    let path = |name: &str| dir.join(name).display().to_string();
    format!(
        r#"{{
  listen: {{ endpoints: {{ router: ["tls/127.0.0.1:{port}"], peer: [], client: [] }} }},
  connect: {{ endpoints: {{ router: [], peer: [], client: ["tls/127.0.0.1:{port}"] }} }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
  transport: {{ link: {{
    protocols: ["tls"],
    tls: {{
      root_ca_certificate: "{ca}",
      listen_certificate: "{cert}",
      listen_private_key: "{key}",
      verify_name_on_connect: true,
    }},
  }} }},
}}"#,
        ca = path("ca.pem"),
        cert = path("router-cert.pem"),
        key = path("router-key.pem"),
    )
}

#[test]
fn a_client_trusting_the_ca_receives_over_tls_and_another_ca_is_refused() {
    let (ca_pem, issuer) = ca("LAC test CA");
    let router_key = KeyPair::generate().expect("router key");
    let router_cert = CertificateParams::new(vec!["localhost".to_owned(), "127.0.0.1".to_owned()])
        .expect("router params")
        .signed_by(&router_key, &issuer)
        .expect("router certificate");

    let port = free_loopback_port();
    let good = TempFile::new("tls.json5", "");
    let dir = good.path.parent().expect("temp dir").to_owned();
    let text = tls_config(
        &dir,
        port,
        &ca_pem,
        &router_cert.pem(),
        &router_key.serialize_pem(),
    );
    std::fs::write(&good.path, text).expect("write config");

    let router = open(&TransportConfig {
        file: Some(good.path.clone()),
        ..TransportConfig::router(&format!("tls/127.0.0.1:{port}"))
    })
    .expect("TLS router");
    let client = open_within(
        TransportConfig {
            file: Some(good.path.clone()),
            role: lac_transport::Role::Client,
            listen: Vec::new(),
            connect: Vec::new(),
        },
        PATIENCE,
    )
    .expect("the TLS client connects in time")
    .expect("TLS client");

    let inbox = Inbox::new(&client, "lac/test/tls", 4).expect("inbox");
    let publisher = lac_transport::reliable_publisher(&router, "lac/test/tls").expect("publisher");
    await_matching(&publisher);
    let payload = vec![42u8; 300_000];
    lac_transport::zenoh::Wait::wait(publisher.put(payload.clone())).expect("put");
    let msg = inbox
        .recv_timeout(PATIENCE)
        .expect("the message arrives over TLS");
    assert!(msg.payload == payload);

    // A client that trusts another CA does not get in: with a bounded connect its open fails.
    let (other_ca, _) = ca("Some other CA");
    let stranger = TempFile::new("stranger.json5", "");
    let text = format!(
        r#"{{
  connect: {{ endpoints: ["tls/127.0.0.1:{port}"], timeout_ms: 1500 }},
  transport: {{ link: {{ tls: {{ root_ca_certificate: "{ca}" }} }} }},
}}"#,
        ca = stranger.path.with_file_name("other-ca.pem").display()
    );
    std::fs::write(stranger.path.with_file_name("other-ca.pem"), other_ca).expect("write CA");
    std::fs::write(&stranger.path, text).expect("write config");
    let refused = open_within(
        TransportConfig {
            file: Some(stranger.path.clone()),
            role: lac_transport::Role::Client,
            listen: Vec::new(),
            connect: Vec::new(),
        },
        PATIENCE,
    )
    .expect("a bounded connect gives up in time");
    match refused {
        Err(err @ TransportError::Open { .. }) => eprintln!("untrusted router refused: {err}"),
        Err(other) => panic!("expected an open error, got {other}"),
        Ok(_) => panic!("a client trusting another CA connected"),
    }
    drop(router);
}
