//! `lighthouse view` against a real daemon: lighthoused on its built-in simulator publishes to
//! this test's Zenoh session, the view (the `lighthouse-cli` library) subscribes on the same
//! session and serves on a loopback port, placing the stations from the daemon's
//! `base/<i>/pose`. One test reads the WebSocket stream with an
//! independent client (tungstenite) and checks the HTTP routes and refusals; one loads the page
//! in headless Chromium (SwiftShader WebGL), asserts on the DOM and the renderer, and saves a
//! screenshot (`target/tmp/view-screenshot.png`). Without Chromium the browser test prints
//! SKIPPED and passes, unless `LIGHTHOUSE_REQUIRE_BROWSER=1` (set by `.ci/run`).

use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

use lighthouse_cli::view::scene::StationPose;
use lighthouse_cli::view::{View, ViewOptions};
use serde_json::Value;

use crate::support::{self, browser, daemon, zenoh};

/// The demo scenario's motes move within about 0.15 m of this point (world frame, metres).
const DEMO_CENTER_M: [f64; 3] = [0.0, 0.6, 0.9];

fn demo_motes() -> BTreeSet<String> {
    lighthouse_sim::Scenario::default_demo()
        .mote_addresses()
        .expect("demo addresses")
        .iter()
        .map(|a| format!("{a:016x}"))
        .collect()
}

fn demo_stations() -> Vec<(u8, Option<String>, StationPose)> {
    let sim = lighthouse_sim::Simulation::new(lighthouse_sim::Scenario::default_demo(), 5)
        .expect("demo scenario");
    sim.station_poses()
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let c = p.center_world_m();
            (
                i as u8,
                None,
                StationPose {
                    center_m: [c.x, c.y, c.z],
                    rotation_world_to_lighthouse: *p.rotation_world_to_lighthouse(),
                },
            )
        })
        .collect()
}

/// The daemon on its simulator and a view on the test's session.
async fn start(name: &str) -> (::zenoh::Session, lighthoused::Daemon, View) {
    let port = zenoh::free_port();
    let session = zenoh::listening_session(port).await;
    let toml = format!(
        "source = \"simulator\"\n[simulator]\nseed = 5\n{}daemon_id = \"{name}\"\n\
         [log]\nsummary_interval_s = 0.0\nstatus_interval_s = 0.25\n",
        daemon::zenoh_table(port)
    );
    let config = lighthoused::Config::from_toml_str(&toml)
        .unwrap_or_else(|e| panic!("test config does not parse: {e}\n{toml}"));
    let daemon = daemon::start(config).await;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind the view");
    // No stations given: the view places them from the daemon's `base/<i>/pose`.
    let view = View::start(&session, listener, ViewOptions::default())
        .await
        .expect("view starts");
    (session, daemon, view)
}

/// One raw HTTP exchange: the status line and the body.
fn http(addr: std::net::SocketAddr, request: &[u8]) -> (String, Vec<u8>) {
    let mut stream = std::net::TcpStream::connect(addr).expect("connect to the view");
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    stream.write_all(request).expect("write request");
    let mut answer = Vec::new();
    let _ = stream.read_to_end(&mut answer);
    let split = answer
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .unwrap_or(answer.len());
    let head = String::from_utf8_lossy(&answer[..split]).to_string();
    let status = head.lines().next().unwrap_or("").to_string();
    (status, answer[(split + 4).min(answer.len())..].to_vec())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_view_streams_the_simulated_scene_over_its_websocket() {
    let (_session, daemon, view) = start("view-ws-e2e").await;
    let addr = view.addr;
    let expected = demo_motes();

    // The routes and the refusals, on raw sockets.
    let checks = tokio::task::spawn_blocking(move || {
        let host = format!("Host: {addr}\r\n");
        let get = |path: &str| {
            http(
                addr,
                format!("GET {path} HTTP/1.1\r\n{host}\r\n").as_bytes(),
            )
        };
        let (status, body) = get("/");
        assert_eq!(status, "HTTP/1.1 200 OK");
        assert!(String::from_utf8_lossy(&body).contains("/app.js"));
        let (status, body) = get("/three.bundle.js");
        assert_eq!(status, "HTTP/1.1 200 OK");
        assert!(
            body.len() > 100_000,
            "three.js bundle: {} bytes",
            body.len()
        );
        assert_eq!(get("/nope").0, "HTTP/1.1 404 Not Found");
        let post = format!("POST / HTTP/1.1\r\n{host}\r\n");
        assert_eq!(
            http(addr, post.as_bytes()).0,
            "HTTP/1.1 405 Method Not Allowed"
        );
        let huge = format!("GET / HTTP/1.1\r\nX: {}\r\n\r\n", "a".repeat(10_000));
        assert_eq!(
            http(addr, huge.as_bytes()).0,
            "HTTP/1.1 431 Request Header Fields Too Large"
        );
        let foreign = format!(
            "GET /ws HTTP/1.1\r\n{host}Origin: http://evil.example\r\nUpgrade: websocket\r\n\
             Connection: Upgrade\r\nSec-WebSocket-Version: 13\r\n\
             Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n"
        );
        assert_eq!(http(addr, foreign.as_bytes()).0, "HTTP/1.1 403 Forbidden");
        let no_key = format!(
            "GET /ws HTTP/1.1\r\n{host}Upgrade: websocket\r\nConnection: Upgrade\r\n\
             Sec-WebSocket-Version: 13\r\n\r\n"
        );
        assert_eq!(http(addr, no_key.as_bytes()).0, "HTTP/1.1 400 Bad Request");
    });
    checks.await.expect("HTTP checks");

    // The stream, read by tungstenite until every demo mote tracks and has moved (<= 30 s).
    let url = format!("ws://{addr}/ws");
    let wanted = expected.clone();
    let stream = tokio::task::spawn_blocking(move || {
        let expected = wanted;
        let (mut ws, response) = tungstenite::connect(url.as_str()).expect("WebSocket connect");
        assert_eq!(response.status(), 101);
        let deadline = Instant::now() + Duration::from_secs(30);
        let mut first: BTreeMap<String, [f64; 3]> = BTreeMap::new();
        let mut moved = BTreeSet::new();
        let (mut scenes, mut tables, mut last_seq) = (0u64, 0u64, 0u64);
        let mut last_scene = Value::Null;
        let mut last_table = Value::Null;
        while Instant::now() < deadline {
            let message = ws.read().expect("read a message");
            let Ok(text) = message.to_text() else {
                continue;
            };
            let msg: Value = serde_json::from_str(text).expect("messages are JSON");
            match msg["type"].as_str() {
                Some("scene") => {
                    let seq = msg["seq"].as_u64().expect("seq");
                    assert!(seq > last_seq, "scene seq {seq} after {last_seq}");
                    last_seq = seq;
                    scenes += 1;
                    for m in msg["motes"].as_array().expect("motes") {
                        let id = m["id"].as_str().unwrap().to_string();
                        let Some(p) =
                            support::position_of(&serde_json::json!({"position_m": m["p"]}))
                        else {
                            continue;
                        };
                        let f = *first.entry(id.clone()).or_insert(p);
                        if support::distance(f, p) > 0.005 {
                            moved.insert(id);
                        }
                    }
                    last_scene = msg;
                }
                Some("table") => {
                    tables += 1;
                    last_table = msg;
                }
                other => panic!("unknown message type {other:?}"),
            }
            let tracking: BTreeSet<String> = last_scene["motes"]
                .as_array()
                .into_iter()
                .flatten()
                .filter(|m| m["state"] == "tracking")
                .map(|m| m["id"].as_str().unwrap().to_string())
                .collect();
            let placed = last_scene["stations"]
                .as_array()
                .is_some_and(|st| st.len() == 2 && st.iter().all(|s| s["center_m"].is_array()));
            if tracking == expected && moved == expected && placed && tables >= 2 && scenes >= 30 {
                break;
            }
        }
        let _ = ws.close(None);
        (scenes, tables, moved, last_scene, last_table)
    });
    let (scenes, tables, moved, scene, table) = stream.await.expect("stream reader");
    let counters = view.hub.counters.snapshot();

    // A client still connected when the view stops is told so: a close frame, 1001 going away.
    let url = format!("ws://{addr}/ws");
    let (mut late, _) = tokio::task::spawn_blocking(move || tungstenite::connect(url.as_str()))
        .await
        .expect("connect task")
        .expect("a second client connects");
    if let tungstenite::stream::MaybeTlsStream::Plain(tcp) = late.get_ref() {
        tcp.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    let late = tokio::task::spawn_blocking(move || {
        let first = late.read().expect("a first message");
        (late, first.is_text())
    });
    let (mut late, got_text) = late.await.expect("reader");
    assert!(got_text);
    drop(view);
    let close_code = tokio::task::spawn_blocking(move || {
        loop {
            match late.read() {
                Ok(tungstenite::Message::Close(frame)) => return frame.map(|f| u16::from(f.code)),
                Ok(_) => continue,
                Err(err) => panic!("no close frame before {err}"),
            }
        }
    })
    .await
    .expect("close reader");
    assert_eq!(close_code, Some(1001), "the view says it is going away");
    let final_stats = daemon::shutdown(daemon).await;
    println!("scene: {scene}\ntable: {table}\nserver: {counters:?}");

    assert_eq!(moved, expected, "every demo mote moved in the stream");
    assert!(
        scenes >= 30 && tables >= 2,
        "{scenes} scenes, {tables} tables"
    );
    assert_eq!(scene["up"], "z");
    for m in scene["motes"].as_array().unwrap() {
        assert_eq!(m["state"], "tracking", "{m}");
        let p = support::position_of(&serde_json::json!({"position_m": m["p"]})).unwrap();
        assert!(support::distance(p, DEMO_CENTER_M) < 0.5, "{m}");
        let r = m["e"]["r"].as_array().expect("an ellipsoid");
        assert!(r.iter().all(|x| x.as_f64().unwrap() > 0.0), "{m}");
    }
    let stations = scene["stations"].as_array().unwrap();
    assert_eq!(stations.len(), 2, "{scene}");
    for (s, (index, _, pose)) in stations.iter().zip(demo_stations()) {
        assert_eq!(s["index"], index, "{s}");
        assert_eq!(s["seen"], true, "{s}");
        assert!(s["q"].is_array(), "{s}");
        let c = support::position_of(&serde_json::json!({ "position_m": s["center_m"] }))
            .expect("the daemon published the station's pose");
        assert!(
            support::distance(c, pose.center_m) < 1e-4,
            "{s} vs {:?}",
            pose.center_m
        );
    }
    let rows = table["rows"].as_array().unwrap();
    let ids: BTreeSet<String> = rows
        .iter()
        .map(|r| r["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(ids, expected, "{table}");
    for r in rows {
        assert!(r["fix_rate_hz"].as_f64().unwrap() > 10.0, "{r}");
        assert_eq!(r["stations_seen"], serde_json::json!(["A", "B"]), "{r}");
        assert!(r["clock_ppm"].is_number(), "{r}");
        // The latest fix's quality class (issue 14): the demo's motes are well observed.
        assert!(
            ["good", "coarse", "unobservable-range"].contains(&r["class"].as_str().unwrap_or("")),
            "{r}"
        );
    }
    assert_eq!(table["view"]["malformed"], 0, "{table}");
    assert!(
        counters.accepted >= 1 && counters.sent >= scenes,
        "{counters:?}"
    );
    assert!(
        counters.refused >= 4,
        "the refused requests are counted: {counters:?}"
    );
    assert!(final_stats.published > 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_page_draws_the_scene_in_headless_chromium() {
    let Some(chromium) = browser::find_chromium() else {
        if std::env::var_os("LIGHTHOUSE_REQUIRE_BROWSER").is_some() {
            panic!("LIGHTHOUSE_REQUIRE_BROWSER is set and no Chromium was found");
        }
        eprintln!(
            "SKIPPED: no chromium on the PATH (apt-get install chromium, or set LIGHTHOUSE_CHROMIUM)"
        );
        return;
    };
    let (_session, daemon, view) = start("view-browser-e2e").await;
    let url = format!("http://{}/", view.addr);
    let expected = demo_motes();
    let profile = support::scratch_dir("view-chromium").expect("scratch dir");
    let shot_path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("view-screenshot.png");
    let shot = shot_path.clone();
    let wanted = expected.clone();
    let page = tokio::task::spawn_blocking(move || {
        let expected = wanted;
        let mut b = browser::Browser::launch(&chromium, &profile, &url).expect("Chromium starts");
        eprintln!("Chromium attached to {url}");
        // null until the page and its script have loaded.
        let probe = r#"(() => {
            const st = document.getElementById('status');
            if (!st || !window.__view) return null;
            return JSON.stringify({
                connected: st.dataset.connected,
                updates: Number(st.dataset.updates),
                frames: Number(st.dataset.frames),
                rows: [...document.querySelectorAll('#motes tr.mote')].map((r) => [r.dataset.mote, r.dataset.state]),
                why: [...document.querySelectorAll('#motes tr.why-row')].map((r) => r.textContent),
                stations: [...document.querySelectorAll('#stations li')].map((l) => [l.dataset.seen, l.dataset.drawn]),
                drawn: window.__view.stations,
                positions: window.__view.positions,
                calls: window.__view.calls,
                webgl: window.__view.webgl2,
            });
        })()"#;
        let deadline = Instant::now() + Duration::from_secs(90);
        let mut first: Option<Value> = None;
        let mut state = Value::Null;
        while Instant::now() < deadline {
            let text = b.eval(probe).expect("probe the page");
            let Some(text) = text.as_str() else {
                std::thread::sleep(Duration::from_millis(500));
                continue;
            };
            state = serde_json::from_str(text).expect("the probe gives JSON");
            let tracking: BTreeSet<String> = state["rows"]
                .as_array()
                .into_iter()
                .flatten()
                .filter(|r| r[1] == "tracking")
                .map(|r| r[0].as_str().unwrap_or("").to_string())
                .collect();
            let base = first.get_or_insert_with(|| state.clone()).clone();
            let moved = expected.iter().all(|id| {
                let p0 = &base["positions"][id];
                let p1 = &state["positions"][id];
                p0.is_array() && p1.is_array() && p0 != p1
            });
            if tracking == expected
                && moved
                && state["drawn"] == 2
                && state["updates"].as_u64().unwrap_or(0) >= 30
                && state["frames"].as_u64().unwrap_or(0) >= 3
            {
                break;
            }
            if tracking == expected && !moved && state["positions"] == base["positions"] {
                // Positions present but not yet updated since the first probe: keep polling.
            } else if !moved {
                first = Some(state.clone());
            }
            std::thread::sleep(Duration::from_millis(500));
        }
        // Select a mote so the plot shows, then take the screenshot.
        let _ = b.eval("document.querySelector('#motes tr.mote') && document.querySelector('#motes tr.mote').click()");
        std::thread::sleep(Duration::from_millis(1500));
        let png = b.screenshot().expect("screenshot");
        std::fs::write(&shot, &png).expect("write the screenshot");
        (state, png.len())
    });
    let (state, png_len) = page.await.expect("browser task");
    let final_stats = daemon::shutdown(daemon).await;
    println!(
        "page state: {state}\nscreenshot: {} ({png_len} bytes)",
        shot_path.display()
    );

    assert_eq!(state["connected"], "true", "{state}");
    assert_eq!(
        state["webgl"], true,
        "WebGL2 (SwiftShader) in the page: {state}"
    );
    let tracking: BTreeSet<String> = state["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r[1] == "tracking")
        .map(|r| r[0].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        tracking, expected,
        "every demo mote listed as tracking: {state}"
    );
    assert_eq!(state["drawn"], 2, "both stations drawn: {state}");
    assert!(
        state["stations"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s[0] == "true" && s[1] == "true"),
        "both stations seen: {state}"
    );
    assert!(state["updates"].as_u64().unwrap() >= 30, "{state}");
    assert!(state["frames"].as_u64().unwrap() >= 3, "{state}");
    assert!(state["calls"].as_u64().unwrap() >= 3, "draw calls: {state}");
    for id in &expected {
        let p = &state["positions"][id];
        let p = support::position_of(&serde_json::json!({ "position_m": p })).expect("a position");
        assert!(support::distance(p, DEMO_CENTER_M) < 0.5, "{id} at {p:?}");
    }
    assert!(png_len > 10_000, "a real screenshot, {png_len} bytes");
    let png = std::fs::read(&shot_path).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(final_stats.published > 0);
}
