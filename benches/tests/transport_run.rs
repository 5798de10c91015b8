//! The transport bench end to end: the binary re-executes itself as the
//! child and every transport delivers verified messages. No timing is
//! asserted, only that each transport measured and the JSON is complete.

use std::process::Command;

#[test]
fn short_run_measures_every_transport_and_writes_json() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("t.json");
    let out = Command::new(env!("CARGO_BIN_EXE_tilt3d-bench"))
        .args(["transport", "--seconds", "0.3", "--rounds", "1", "--payload", "scan", "--payload", "layer"])
        .args(["--placement", "same", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("iceoryx2/uds_serde"), "{stdout}");

    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["bench"], "transport");
    assert!(v["machine"]["nproc"].as_u64().unwrap() >= 1);
    assert!(!v["machine"]["cpu_model"].as_str().unwrap().is_empty());
    let results = v["results"].as_array().unwrap();
    assert_eq!(results.len(), 2);
    for (r, payload) in results.iter().zip(["scan_packet", "map_layer"]) {
        assert_eq!(r["payload"], payload);
        assert_eq!(r["placement"], "same_core");
        let links: Vec<&str> = r["links"].as_array().unwrap().iter().map(|l| l["link"].as_str().unwrap()).collect();
        assert_eq!(links, ["iceoryx2", "uds_serde", "uds_raw"]);
        for l in r["links"].as_array().unwrap() {
            let n = l["round_trip"]["count"].as_u64().unwrap();
            assert!(n > 0, "{payload} {}: no round trip measured", l["link"]);
            // two one-way samples per round trip
            assert_eq!(l["one_way"]["count"].as_u64().unwrap(), 2 * n);
            assert!(l["message_bytes"].as_u64().unwrap() > 0);
        }
        assert!(r["ratio_iceoryx2_over_uds_serde"]["round_trip_p50"].as_f64().is_some());
    }
    // iceoryx2 carries the fixed layout: the sizes the wire types assert
    assert_eq!(results[0]["links"][0]["message_bytes"], 864);
    assert_eq!(results[1]["links"][0]["message_bytes"], 180_032);
}

#[test]
fn bad_arguments_fail_with_the_option_named() {
    let out = Command::new(env!("CARGO_BIN_EXE_tilt3d-bench")).args(["transport", "--rounds", "0"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rounds"));
}
