//! The shipped access-control file (deploy/zenoh-acl.example.json5) does
//! what the README says, enforced by Zenoh itself: sessions must log in, a
//! logged-in viewer gets the map but its turntable commands go unanswered,
//! the operator's are answered. Real Zenoh sessions on loopback TCP.

use std::path::Path;
use std::time::Duration;

use tilt3d_bridge::session::{open, zenoh_config};
use tilt3d_config::{ZenohLink, ZenohMode};
use zenoh::Wait as _;

fn example() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/zenoh-acl.example.json5")
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A client session of `user` (None: no credentials) to the robot on `port`.
fn client(port: u16, user: Option<(&str, &str)>) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]")).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    if let Some((u, p)) = user {
        c.insert_json5("transport/auth/usrpwd/user", &format!("{u:?}")).unwrap();
        c.insert_json5("transport/auth/usrpwd/password", &format!("{p:?}")).unwrap();
    }
    zenoh::open(c).wait()
}

/// Replies to a command query within 3 s (0 or 1).
fn ask(s: &zenoh::Session, key: &str) -> usize {
    let replies = s.get(key).timeout(Duration::from_secs(3)).wait().unwrap();
    let mut n = 0;
    while let Ok(r) = replies.recv() {
        n += usize::from(r.result().is_ok());
    }
    n
}

#[test]
fn logged_in_viewers_get_the_map_only_the_operator_may_command() {
    let d = tempfile::tempdir().unwrap();
    let users = d.path().join("zenoh-users.txt");
    std::fs::write(&users, "operator:op-secret\nfleet:fleet-secret\n").unwrap();
    // The example as shipped, with the dictionary in the temp dir.
    let text = std::fs::read_to_string(example())
        .unwrap()
        .replace("/etc/tilt3d/zenoh-users.txt", &users.display().to_string());
    std::fs::write(d.path().join("acl.json5"), text).unwrap();
    let port = free_port();
    let link = ZenohLink {
        mode: ZenohMode::Peer,
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        zenoh_config: "acl.json5".into(),
        ..ZenohLink::default()
    };
    // The config the bridge builds from it is valid for Zenoh.
    zenoh_config(&link, Some(&d.path().join("robot.toml"))).unwrap();
    let robot = open(&link, Some(&d.path().join("robot.toml"))).unwrap();
    let command = "tilt3d/robot-a/turntable/command";
    let _queryable = robot
        .declare_queryable(command)
        .callback(|q| {
            let _ = q.reply(q.key_expr().clone(), "accepted").wait();
        })
        .wait()
        .unwrap();
    let tiles = robot.declare_publisher("tilt3d/robot-a/map/tile").wait().unwrap();

    // Without credentials: no session.
    assert!(client(port, None).is_err(), "a session without a login was let in");
    assert!(client(port, Some(("operator", "wrong"))).is_err(), "a wrong password was let in");

    let viewer = client(port, Some(("fleet", "fleet-secret"))).expect("the fleet's login");
    let operator = client(port, Some(("operator", "op-secret"))).expect("the operator's login");
    let got = viewer.declare_subscriber("tilt3d/robot-a/map/tile").wait().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    for _ in 0..5 {
        tiles.put(vec![7u8; 64]).wait().unwrap();
    }
    let mut n = 0;
    while got.recv_timeout(Duration::from_secs(2)).ok().flatten().is_some() {
        n += 1;
        if n == 5 {
            break;
        }
    }
    assert_eq!(n, 5, "the viewer gets the map");
    assert_eq!(ask(&viewer, command), 0, "a viewer's command is not answered");
    assert_eq!(ask(&operator, command), 1, "the operator's command is answered");
}
