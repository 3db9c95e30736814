//! The real `lighthoused` binary: SIGTERM under load exits cleanly; a config with a typo or a
//! missing poses file fails at once with a message naming the problem.

use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Duration;

use lighthouse_sim::Simulation;

use crate::sim_serial::scenario;
use crate::support::rig::Rig;

/// Starts `lighthoused --config <config>` with piped output.
fn spawn_daemon(config: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_lighthoused"))
        .arg("--config")
        .arg(config)
        .env("RUST_LOG", "info")
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn lighthoused")
}

/// Drains a child's pipe on a thread (so a full pipe never blocks the daemon).
fn drain(mut pipe: impl Read + Send + 'static) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut text = String::new();
        let mut bytes = Vec::new();
        let _ = pipe.read_to_end(&mut bytes);
        text.push_str(&String::from_utf8_lossy(&bytes));
        text
    })
}

/// Waits for the child to exit, at most `within`; kills it and panics if it does not.
async fn wait_exit(child: &mut Child, within: Duration) -> ExitStatus {
    let deadline = tokio::time::Instant::now() + within;
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            return status;
        }
        if tokio::time::Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("lighthoused did not exit within {within:?}");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Sends SIGTERM to `pid` (the shell's builtin `kill`: no extra crate, no procps needed).
fn sigterm(pid: u32) {
    let status = Command::new("sh")
        .arg("-c")
        .arg(format!("kill -TERM {pid}"))
        .status()
        .expect("sh -c kill");
    assert!(status.success(), "kill -TERM {pid} failed");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn sigterm_under_load_stops_the_binary_cleanly() {
    let mut sim = Simulation::new(scenario(3), 21).expect("scenario");
    let mut rig = Rig::new("sigterm", &sim).await;
    let config_path = rig.pty.dir().join("lighthoused.toml");
    std::fs::write(&config_path, rig.setup.toml()).expect("write config");
    let mut child = spawn_daemon(&config_path);
    let stdout = drain(child.stdout.take().expect("stdout"));
    let stderr = drain(child.stderr.take().expect("stderr"));

    // Load: the simulator (about 2x real time) until poses flow, then keep writing while the
    // signal lands.
    let start = tokio::time::Instant::now();
    loop {
        rig.feed(&mut sim, 0.1, |_| {}).await;
        if let Ok(Ok(_)) =
            tokio::time::timeout(Duration::from_millis(50), rig.subscriber.recv_async()).await
        {
            break;
        }
        if start.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "the binary published no pose within 30 s\nstderr:\n{}",
                stderr.join().unwrap_or_default()
            );
        }
    }
    rig.feed(&mut sim, 0.2, |_| {}).await;
    sigterm(child.id());
    // Keep the gateway busy while the daemon drains (writes may stall once it closed the port).
    let _ = tokio::time::timeout(Duration::from_millis(300), rig.feed(&mut sim, 0.3, |_| {})).await;
    let status = wait_exit(&mut child, Duration::from_secs(15)).await;
    let stderr = stderr.join().expect("stderr thread");
    let stdout = stdout.join().expect("stdout thread");
    assert!(
        status.success(),
        "exit status {status:?} after SIGTERM\nstderr:\n{stderr}\nstdout:\n{stdout}"
    );
    assert!(
        !stderr.contains("panicked") && !stdout.contains("panicked"),
        "a panic during shutdown:\n{stderr}"
    );
}

/// Runs the binary on a config text; it must fail within 15 s. Returns its stderr.
async fn failing_start(name: &str, config: &str) -> String {
    let dir = crate::support::scratch_dir(name).expect("scratch dir");
    let path = dir.join("lighthoused.toml");
    std::fs::write(&path, config).expect("write config");
    let mut child = spawn_daemon(&path);
    let stdout = drain(child.stdout.take().expect("stdout"));
    let stderr = drain(child.stderr.take().expect("stderr"));
    let status = wait_exit(&mut child, Duration::from_secs(15)).await;
    let stderr = stderr.join().expect("stderr thread");
    let _ = stdout.join();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        !status.success(),
        "lighthoused started with a bad config:\n{config}"
    );
    assert!(
        !stderr.contains("panicked"),
        "a panic instead of a message:\n{stderr}"
    );
    stderr
}

#[tokio::test(flavor = "multi_thread")]
async fn a_typo_in_a_config_key_is_named() {
    let stderr = failing_start(
        "typo",
        "[motes]\nmax_motse = 10\n[zenoh]\nmulticast_scouting = false\n",
    )
    .await;
    assert!(
        stderr.contains("max_motse"),
        "the message names the key:\n{stderr}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_missing_poses_file_is_named() {
    let missing = "/nonexistent-lighthouse-e2e/poses-missing.json";
    let stderr = failing_start(
        "noposes",
        &format!(
            "poses = \"{missing}\"\n[[gateway]]\npath = \"/dev/null\"\n[zenoh]\nmulticast_scouting = false\n"
        ),
    )
    .await;
    assert!(
        stderr.contains(missing),
        "the message names the file:\n{stderr}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_that_cannot_be_opened_is_a_startup_error() {
    let record = "/nonexistent-lighthouse-e2e/capture.raw";
    let stderr = failing_start(
        "norecord",
        &format!(
            "[simulator]\nrecord = \"{record}\"\n[zenoh]\nmulticast_scouting = false\nlisten = [\"tcp/127.0.0.1:0\"]\n"
        ),
    )
    .await;
    assert!(
        stderr.contains(record),
        "the message names the file:\n{stderr}"
    );
    assert!(
        stderr.contains("record_best_effort"),
        "and the way out:\n{stderr}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_infinite_status_interval_is_a_startup_error_naming_the_key() {
    let stderr = failing_start("infstatus", "[log]\nstatus_interval_s = inf\n").await;
    assert!(stderr.contains("log.status_interval_s"), "{stderr}");
}
