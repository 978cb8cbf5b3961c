//! Every shipped Zenoh config parses and passes `open`'s checks in every role.

use std::path::{Path, PathBuf};

use lac_transport::zenoh::Config;
use lac_transport::{LOCAL_JSON5, Role, TransportConfig, resolve};

fn shipped() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/zenoh");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|err| panic!("{}: {err}", dir.display()))
        .map(|entry| entry.expect("entry").path())
        .filter(|path| path.extension().is_some_and(|ext| ext == "json5"))
        .collect();
    files.sort();
    files
}

#[test]
fn every_shipped_config_parses_and_passes_the_checks() {
    let files = shipped();
    let names: Vec<_> = files
        .iter()
        .filter_map(|path| path.file_name()?.to_str())
        .collect();
    assert_eq!(names, ["local.json5", "multi-machine.json5", "tls.json5"]);
    for path in &files {
        let shown = path.display();
        let raw = Config::from_file(path).unwrap_or_else(|err| panic!("{shown}: {err}"));
        assert_eq!(
            raw.get_json("scouting/multicast/enabled").expect("key"),
            "false",
            "{shown}"
        );
        assert_eq!(
            raw.get_json("scouting/gossip/enabled").expect("key"),
            "false",
            "{shown}"
        );
        for role in [Role::Router, Role::Client, Role::Peer] {
            let cfg = TransportConfig {
                file: Some(path.clone()),
                role,
                listen: Vec::new(),
                connect: Vec::new(),
            };
            let config = resolve(&cfg).unwrap_or_else(|err| panic!("{shown} as {role}: {err}"));
            assert_eq!(
                config.get_json("scouting/multicast/enabled").expect("key"),
                "false"
            );
            let listen = config.get_json("listen/endpoints").expect("key");
            assert!(
                listen.contains("127.0.0.1"),
                "{shown}: router listens on {listen}"
            );
        }
    }
}

#[test]
fn the_embedded_default_is_local_json5() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/zenoh/local.json5");
    assert_eq!(
        std::fs::read_to_string(path).expect("local.json5"),
        LOCAL_JSON5
    );
    let config = Config::from_json5(LOCAL_JSON5).expect("the embedded default parses");
    assert_eq!(config.get_json("mode").expect("mode"), "\"router\"");
}
