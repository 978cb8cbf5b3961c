//! What `resolve` and `open` refuse: multicast scouting, gossip, all-interfaces listeners, a
//! port already taken, and a bounded client's router that is not there.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use lac_transport::zenoh::Wait;
use lac_transport::{
    Role, TransportConfig, TransportError, free_loopback_port, open, open_client_within, resolve,
};

use crate::common::{loopback, router};

/// A config file with `text` in a fresh temporary directory, removed when dropped.
pub struct TempFile {
    pub path: PathBuf,
}

impl TempFile {
    pub fn new(name: &str, text: &str) -> TempFile {
        let dir =
            std::env::temp_dir().join(format!("lac-transport-test-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join(name);
        std::fs::write(&path, text).expect("write config");
        TempFile { path }
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if let Some(dir) = self.path.parent() {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

fn config_error(result: Result<impl std::fmt::Debug, TransportError>) -> (String, String) {
    match result {
        Err(err @ TransportError::Config { .. }) => {
            let text = err.to_string();
            let TransportError::Config { key, .. } = err else {
                unreachable!()
            };
            (key, text)
        }
        other => panic!("expected a config error, got {other:?}"),
    }
}

#[test]
fn a_file_enabling_multicast_scouting_is_refused_naming_the_key() {
    let file = TempFile::new(
        "multicast.json5",
        "{ scouting: { multicast: {\n enabled: true } } }",
    );
    for role in [Role::Router, Role::Client, Role::Peer] {
        let cfg = TransportConfig {
            file: Some(file.path.clone()),
            role,
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: vec!["tcp/127.0.0.1:7447".into()],
        };
        let (key, text) = config_error(resolve(&cfg));
        assert_eq!(key, "scouting/multicast/enabled");
        assert!(text.contains("scouting/multicast/enabled") && text.contains("allowed: false"));
        let (key, _) = config_error(open(&cfg));
        assert_eq!(key, "scouting/multicast/enabled");
    }
}

#[test]
fn a_file_enabling_gossip_is_refused_naming_the_key() {
    let file = TempFile::new(
        "gossip.json5",
        "{ scouting: { gossip: { enabled: true } } }",
    );
    let cfg = TransportConfig {
        file: Some(file.path.clone()),
        ..TransportConfig::client("tcp/127.0.0.1:7447")
    };
    let (key, _) = config_error(resolve(&cfg));
    assert_eq!(key, "scouting/gossip/enabled");
}

#[test]
fn listening_on_every_interface_is_refused_naming_the_key() {
    // Only `resolve` is called with these: nothing here may ever bind an all-interfaces address.
    let v4 = ["tcp", "0.0.0.0:7447"].join("/");
    let (key, text) = config_error(resolve(&TransportConfig::router(&v4)));
    assert_eq!(key, "listen/endpoints");
    assert!(text.contains(&v4), "{text}");
    let v6 = ["tcp", "[::]:7447"].join("/");
    let (key, _) = config_error(resolve(&TransportConfig::router(&v6)));
    assert_eq!(key, "listen/endpoints");

    // From a file, too.
    let file = TempFile::new(
        "listen.json5",
        &format!("{{ listen: {{ endpoints: {{ router: [\"{v4}\"] }} }} }}"),
    );
    let cfg = TransportConfig {
        file: Some(file.path.clone()),
        role: Role::Router,
        listen: Vec::new(),
        connect: Vec::new(),
    };
    let (key, _) = config_error(resolve(&cfg));
    assert_eq!(key, "listen/endpoints");

    // A router or peer naming no listen endpoint would get Zenoh's default, every interface.
    for role in [Role::Router, Role::Peer] {
        let cfg = TransportConfig {
            file: None,
            role,
            listen: Vec::new(),
            connect: Vec::new(),
        };
        let (key, text) = config_error(resolve(&cfg));
        assert_eq!(key, "listen/endpoints", "{role}");
        assert!(text.contains("Zenoh's default"), "{text}");
    }
}

#[test]
fn the_overrides_and_forced_settings_are_in_the_resolved_config() {
    let config = resolve(&TransportConfig::client("tcp/127.0.0.1:7447")).expect("resolves");
    let get = |key: &str| config.get_json(key).expect(key);
    assert_eq!(get("mode"), "\"client\"");
    assert_eq!(get("scouting/multicast/enabled"), "false");
    assert_eq!(get("scouting/gossip/enabled"), "false");
    assert_eq!(get("connect/endpoints"), "[\"tcp/127.0.0.1:7447\"]");
    assert_eq!(get("connect/timeout_ms"), "-1");
    assert_eq!(get("connect/exit_on_failure"), "false");
    let config = resolve(&TransportConfig::router("tcp/127.0.0.1:7447")).expect("resolves");
    assert_eq!(config.get_json("mode").expect("mode"), "\"router\"");
    assert_eq!(
        config.get_json("listen/endpoints").expect("listen"),
        "[\"tcp/127.0.0.1:7447\"]"
    );
}

#[test]
fn a_router_that_cannot_bind_its_port_fails_naming_the_endpoint() {
    let (_first, endpoint) = router();
    match open(&TransportConfig::router(&endpoint)) {
        Err(err @ TransportError::Open { .. }) => {
            let text = err.to_string();
            assert!(text.contains(&endpoint), "{text}");
            eprintln!("second router on {endpoint}: {text}");
        }
        Err(other) => panic!("expected an open error, got {other}"),
        Ok(_) => panic!("a second router bound {endpoint}"),
    }
}

#[test]
fn an_invalid_key_expression_is_an_error_naming_it() {
    let (session, _) = router();
    match lac_transport::reliable_publisher(&session, "lac//bad") {
        Err(TransportError::KeyExpr { key, .. }) => assert_eq!(key, "lac//bad"),
        other => panic!(
            "expected a key expression error, got {:?}",
            other.map(|_| ())
        ),
    }
}

#[test]
fn a_bounded_client_gives_up_on_a_missing_router_and_reaches_a_present_one() {
    let nobody = loopback(free_loopback_port());
    let start = Instant::now();
    match open_client_within(&nobody, Duration::from_millis(300)) {
        Err(err @ TransportError::Open { .. }) => {
            let text = err.to_string();
            assert!(text.contains(&nobody), "{text}");
        }
        Err(other) => panic!("expected an open error, got {other}"),
        Ok(_) => panic!("a client reached a router on {nobody}, where none was opened"),
    }
    let waited = start.elapsed();
    assert!(waited < Duration::from_secs(5), "gave up after {waited:?}");

    let (router, endpoint) = router();
    let client = open_client_within(&endpoint, Duration::from_secs(5)).expect("reaches it");
    let routers: Vec<_> = client.info().routers_zid().wait().collect();
    assert_eq!(routers, vec![router.zid()], "the client's router");
}
