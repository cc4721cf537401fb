//! `serve --zenoh-config FILE`: the file is the base, the flags complete it, and the settings
//! the daemon relies on are its own whatever the file says.

use envopt::service::{zenoh_config, ServeConfig};

fn file(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("envopt-zconf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn get(z: &zenoh::Config, key: &str) -> serde_json::Value {
    serde_json::from_str(&z.get_json(key).unwrap()).unwrap()
}

#[test]
fn the_file_is_the_base_and_the_flags_complete_it() {
    let tls = file(
        "tls.json5",
        r#"{ mode: "client", listen: { endpoints: ["tls/127.0.0.1:7448"] },
             scouting: { multicast: { enabled: true } },
             transport: { link: { tls: { enable_mtls: true, root_ca_certificate: "ca.pem" } } } }"#,
    );
    let c = ServeConfig { listen: vec![], zenoh_file: Some(tls.clone()), ..ServeConfig::default() };
    let z = zenoh_config(&c).unwrap();
    assert_eq!(get(&z, "listen/endpoints"), serde_json::json!(["tls/127.0.0.1:7448"]), "the file's endpoints");
    assert_eq!(get(&z, "transport/link/tls/enable_mtls"), serde_json::json!(true), "the file's TLS");
    assert_eq!(get(&z, "transport/link/tls/root_ca_certificate"), serde_json::json!("ca.pem"));
    assert_eq!(get(&z, "mode"), serde_json::json!("router"), "the daemon's own mode");
    assert_eq!(get(&z, "scouting/multicast/enabled"), serde_json::json!(false), "--multicast decides");
    // --listen replaces the file's endpoints.
    let c = ServeConfig { listen: vec!["tcp/127.0.0.1:7000".into()], zenoh_file: Some(tls), ..ServeConfig::default() };
    assert_eq!(get(&zenoh_config(&c).unwrap(), "listen/endpoints"), serde_json::json!(["tcp/127.0.0.1:7000"]));
    // Neither the flags nor the file: the default endpoint.
    let empty = file("empty.json5", "{}");
    let c = ServeConfig { listen: vec![], zenoh_file: Some(empty), ..ServeConfig::default() };
    assert_eq!(get(&zenoh_config(&c).unwrap(), "listen/endpoints"), serde_json::json!(["tcp/127.0.0.1:7447"]));
    let c = ServeConfig { listen: vec![], ..ServeConfig::default() };
    assert_eq!(get(&zenoh_config(&c).unwrap(), "listen/endpoints"), serde_json::json!(["tcp/127.0.0.1:7447"]));
}

#[test]
fn a_bad_file_or_endpoint_is_a_configuration_error_without_source_paths() {
    for (name, text) in [("bad.json5", "{ mode: "), ("unknown.json5", "{ no_such_section: { x: 1 } }")] {
        let c = ServeConfig { zenoh_file: Some(file(name, text)), ..ServeConfig::default() };
        let e = zenoh_config(&c).map(|_| ()).expect_err("refused").to_string();
        assert!(e.contains("--zenoh-config") && e.contains(name), "{e}");
        assert!(!e.contains(".rs:"), "a source path leaked: {e}");
    }
    let c = ServeConfig { listen: vec!["udp/127.0.0.1:7447".into()], ..ServeConfig::default() };
    let e = zenoh_config(&c).map(|_| ()).expect_err("refused").to_string();
    assert!(e.contains("tcp and tls"), "{e}");
    let c = ServeConfig { listen: vec!["tls/127.0.0.1:7447".into()], ..ServeConfig::default() };
    assert!(zenoh_config(&c).is_ok());
}
