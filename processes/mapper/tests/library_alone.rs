//! The mapping core as a library: without the `node` feature (the process
//! binary's), its dependency tree holds no IPC, CLI, serial or network crate,
//! so the simulator, the replay, viz and the bench compile none of them for
//! it. Read from `cargo tree`, so a dependency added to the library's list
//! instead of behind `node` fails here.

use std::process::Command;

#[test]
fn the_mapping_core_depends_on_no_ipc_cli_or_network_crate() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let manifest = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml");
    let tree = |features: &[&str]| {
        let out = Command::new(&cargo)
            .args(["tree", "--offline", "--locked", "-e", "normal", "--prefix", "none", "--manifest-path", manifest])
            .args(["-p", "tilt3d-mapper"])
            .args(features)
            .output()
            .expect("cargo tree runs");
        assert!(out.status.success(), "cargo tree: {}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).unwrap();
        text.lines().filter_map(|l| l.split(' ').next().map(str::to_string)).collect::<Vec<_>>()
    };
    let forbidden = ["iceoryx2", "tilt3d-common", "clap", "anyhow", "serialport", "zenoh", "tokio", "foxglove"];
    let alone = tree(&["--no-default-features"]);
    assert!(alone.iter().any(|c| c == "nalgebra"), "the tree was read: {alone:?}");
    for f in forbidden {
        assert!(!alone.iter().any(|c| c == f), "{f} in the mapping core's tree without `node`");
    }
    // The process binary does have its IPC (the check above can fail).
    let node = tree(&[]);
    assert!(node.iter().any(|c| c == "iceoryx2"), "the `node` feature brings iceoryx2");
}
