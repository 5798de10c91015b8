//! A Zenoh session from a [`ZenohLink`] (the bridge's and the fleet's).

use std::path::Path;

use tilt3d_config::ZenohLink;
use zenoh::Wait as _;

/// Why a Zenoh session could not be opened. Messages name the setting.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("Zenoh configuration file {path}: {detail}")]
    ConfigFile { path: String, detail: String },
    #[error("Zenoh setting {key} = {value}: {detail}")]
    Setting { key: &'static str, value: String, detail: String },
    #[error("cannot open the Zenoh session ({mode}, connect {connect:?}, listen {listen:?}): {detail}")]
    Open { mode: &'static str, connect: Vec<String>, listen: Vec<String>, detail: String },
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// The Zenoh configuration of `link`: its `zenoh_config` file (resolved
/// against `config_path`'s directory) first, then mode, endpoints and
/// scouting on top.
pub fn zenoh_config(link: &ZenohLink, config_path: Option<&Path>) -> Result<zenoh::Config, SessionError> {
    let mut c = if link.zenoh_config.as_os_str().is_empty() {
        zenoh::Config::default()
    } else {
        let path = tilt3d_config::resolve_relative(config_path, &link.zenoh_config);
        zenoh::Config::from_file(&path)
            .map_err(|e| SessionError::ConfigFile { path: path.display().to_string(), detail: e.to_string() })?
    };
    let mut set = |key: &'static str, value: String| {
        c.insert_json5(key, &value).map_err(|e| SessionError::Setting { key, value, detail: e.to_string() })
    };
    set("mode", format!("{:?}", link.mode.as_str()))?;
    if !link.connect.is_empty() {
        set("connect/endpoints", json_list(&link.connect))?;
    }
    if !link.listen.is_empty() {
        set("listen/endpoints", json_list(&link.listen))?;
    }
    set("scouting/multicast/enabled", link.multicast_scouting.to_string())?;
    Ok(c)
}

/// Opens the session. In peer and router mode this succeeds with nobody
/// reachable (Zenoh keeps trying the `connect` endpoints in the
/// background); a client needs its router now.
pub fn open(link: &ZenohLink, config_path: Option<&Path>) -> Result<zenoh::Session, SessionError> {
    let c = zenoh_config(link, config_path)?;
    let session = zenoh::open(c).wait().map_err(|e| SessionError::Open {
        mode: link.mode.as_str(),
        connect: link.connect.clone(),
        listen: link.listen.clone(),
        detail: e.to_string(),
    })?;
    tracing::info!(zid = %session.zid(), mode = link.mode.as_str(), connect = ?link.connect, listen = ?link.listen, "Zenoh session open");
    Ok(session)
}

/// Zenoh sessions this one is connected to right now (peers and routers).
pub fn connected(session: &zenoh::Session) -> usize {
    let info = session.info();
    info.peers_zid().wait().count() + info.routers_zid().wait().count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tilt3d_config::ZenohMode;

    #[test]
    fn a_zenoh_file_is_read_first_and_our_keys_go_on_top() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("z.json5"), "{ mode: \"client\", scouting: { multicast: { enabled: true } } }")
            .unwrap();
        let link = ZenohLink {
            mode: ZenohMode::Router,
            listen: vec!["tcp/127.0.0.1:0".into()],
            zenoh_config: "z.json5".into(),
            ..ZenohLink::default()
        };
        let c = zenoh_config(&link, Some(&d.path().join("robot.toml"))).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"router\"");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert!(c.get_json("listen/endpoints").unwrap().contains("tcp/127.0.0.1:0"));

        let missing = ZenohLink { zenoh_config: "nope.json5".into(), ..ZenohLink::default() };
        let e = zenoh_config(&missing, Some(&d.path().join("robot.toml"))).unwrap_err().to_string();
        assert!(e.contains("nope.json5"), "{e}");
        std::fs::write(d.path().join("bad.json5"), "{ mode: ").unwrap();
        let bad = ZenohLink { zenoh_config: "bad.json5".into(), ..ZenohLink::default() };
        let e = zenoh_config(&bad, Some(&d.path().join("robot.toml"))).unwrap_err().to_string();
        assert!(e.contains("bad.json5"), "{e}");
    }

    #[test]
    fn a_client_without_its_router_fails_with_the_endpoint_named() {
        // A port nothing listens on (bound, then freed).
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let link = ZenohLink {
            mode: ZenohMode::Client,
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            ..ZenohLink::default()
        };
        let mut c = zenoh_config(&link, None).unwrap();
        c.insert_json5("connect/timeout_ms", "200").unwrap();
        let e = zenoh::open(c).wait();
        assert!(e.is_err(), "a client opened with no router");
        let e = open(&link, None).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains(&port.to_string()), "{e}");
    }
}
