//! Hosts on this machine for the multi-host tests: one network namespace per host (router,
//! gateway hosts, tracker, viewer), each host joined to the router's namespace by a veth pair of
//! its own (`10.<net>.<k>.2` on the host, `10.<net>.<k>.1` on the router); processes started in
//! them with `ip netns exec`; the site's certificates made by `deploy/secure/make-certs.sh`
//! and its configs taken from `deploy/secure/` with the paths and addresses of the test.
//!
//! Needs root and iproute2's `ip`: [`Site::new`] returns `None` (the test prints why and
//! skips) where namespaces cannot be made, unless `LIGHTHOUSE_REQUIRE_NETNS=1` (CI), then it
//! panics.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};

/// The repository's root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run `ip` (iproute2): {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`ip {}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// A set of hosts (namespaces) joined to a router namespace.
pub struct Site {
    tag: String,
    net: u8,
    hosts: Vec<String>,
    /// The test's scratch directory (configs, certificates, logs).
    pub dir: PathBuf,
    children: Vec<(String, Child)>,
}

/// Skips (or, with `LIGHTHOUSE_REQUIRE_NETNS=1`, fails) with `why`.
fn unavailable(why: &str) -> Option<Site> {
    if std::env::var("LIGHTHOUSE_REQUIRE_NETNS").is_ok_and(|v| v == "1") {
        panic!("network namespaces required (LIGHTHOUSE_REQUIRE_NETNS=1) but unavailable: {why}");
    }
    eprintln!("SKIPPED: network namespaces unavailable ({why}); run as root with iproute2");
    None
}

impl Site {
    /// A router namespace and one namespace per name in `hosts` (`g1`, `t`, ...), or `None`
    /// where namespaces cannot be made (see the module docs).
    pub fn new(name: &str, hosts: &[&str]) -> Option<Site> {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let tag = format!("{:03x}{n}", pid % 4096);
        let net = 100 + ((pid as u8).wrapping_mul(7).wrapping_add(n as u8 * 13)) % 100;
        let dir = super::scratch_dir(name).expect("scratch dir");
        let mut site = Site {
            tag,
            net,
            hosts: Vec::new(),
            dir,
            children: Vec::new(),
        };
        if let Err(why) = site.build(hosts) {
            return unavailable(&why);
        }
        Some(site)
    }

    fn ns(&self, host: &str) -> String {
        format!("lh{}-{host}", self.tag)
    }

    fn veth(&self, host: &str, router_side: bool) -> String {
        format!("l{}{host}{}", self.tag, if router_side { "r" } else { "" })
    }

    fn build(&mut self, hosts: &[&str]) -> Result<(), String> {
        let router = self.ns("r");
        ip(&["netns", "add", &router])?;
        self.hosts.push("r".into());
        ip(&["-n", &router, "link", "set", "lo", "up"])?;
        for (k, host) in hosts.iter().enumerate() {
            let ns = self.ns(host);
            ip(&["netns", "add", &ns])?;
            self.hosts.push(host.to_string());
            let (a, b) = (self.veth(host, false), self.veth(host, true));
            ip(&["link", "add", &a, "type", "veth", "peer", "name", &b])?;
            ip(&["link", "set", &a, "netns", &ns])?;
            ip(&["link", "set", &b, "netns", &router])?;
            let (host_ip, router_ip) = (
                format!("10.{}.{}.2/24", self.net, k + 1),
                format!("10.{}.{}.1/24", self.net, k + 1),
            );
            ip(&["-n", &router, "addr", "add", &router_ip, "dev", &b])?;
            ip(&["-n", &router, "link", "set", &b, "up"])?;
            ip(&["-n", &ns, "addr", "add", &host_ip, "dev", &a])?;
            ip(&["-n", &ns, "link", "set", &a, "up"])?;
            ip(&["-n", &ns, "link", "set", "lo", "up"])?;
        }
        Ok(())
    }

    /// The router's address as `host` reaches it.
    pub fn router_ip(&self, host: &str) -> String {
        let k = self
            .hosts
            .iter()
            .skip(1)
            .position(|h| h == host)
            .expect("a host of the site");
        format!("10.{}.{}.1", self.net, k + 1)
    }

    /// Makes the CA and the certificates (router SAN: every router address) for these gateway
    /// ids with `deploy/secure/make-certs.sh`; returns the directory.
    pub fn make_certs(&self, gateways: &[&str]) -> PathBuf {
        let pki = self.dir.join("pki");
        let san: Vec<String> = self
            .hosts
            .iter()
            .skip(1)
            .map(|h| format!("IP:{}", self.router_ip(h)))
            .collect();
        let out = Command::new(repo().join("deploy/secure/make-certs.sh"))
            .arg(&pki)
            .arg(san.join(","))
            .args(gateways)
            .output()
            .expect("run make-certs.sh");
        assert!(
            out.status.success(),
            "make-certs.sh: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        pki
    }

    /// `deploy/secure/<file>` with `/etc/lighthouse/pki/` replaced by `pki`, the router's name
    /// by `router_ip` and the `replace` pairs applied, written into the scratch dir as `name`.
    pub fn config_from(
        &self,
        file: &str,
        name: &str,
        pki: &Path,
        router_ip: &str,
        replace: &[(&str, &str)],
    ) -> PathBuf {
        let mut text = std::fs::read_to_string(repo().join("deploy/secure").join(file))
            .expect("deploy/secure file");
        text = text.replace("/etc/lighthouse/pki/", &format!("{}/", pki.display()));
        text = text.replace("router.lab.example", router_ip);
        for (from, to) in replace {
            text = text.replace(from, to);
        }
        let path = self.dir.join(name);
        std::fs::write(&path, text).expect("write config");
        path
    }

    /// Starts `program` with `args` in `host`'s namespace, its output in `<dir>/<label>.log`.
    pub fn spawn(
        &mut self,
        host: &str,
        label: &str,
        program: &Path,
        args: &[&str],
        env: &[(&str, &str)],
    ) {
        let log = std::fs::File::create(self.dir.join(format!("{label}.log"))).expect("log");
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", &self.ns(host)])
            .arg(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(log.try_clone().expect("log"))
            .stderr(log)
            // LIGHTHOUSE_NETNS_LOG: the site processes' RUST_LOG, to diagnose a failure
            // (e.g. `info,zenoh_transport=debug`).
            .env(
                "RUST_LOG",
                std::env::var("LIGHTHOUSE_NETNS_LOG").unwrap_or_else(|_| "info".to_string()),
            );
        for (k, v) in env {
            cmd.env(k, v);
        }
        let child = cmd.spawn().expect("spawn in the namespace");
        self.children.push((label.to_string(), child));
    }

    /// Sends `signal` (e.g. `KILL`, `TERM`) to the process `label` and waits for it.
    pub fn stop(&mut self, label: &str, signal: &str) {
        if let Some(i) = self.children.iter().position(|(l, _)| l == label) {
            let (_, mut child) = self.children.remove(i);
            // `ip netns exec` execs the program: the child's pid is the program's.
            let _ = Command::new("kill")
                .args([&format!("-{signal}"), &child.id().to_string()])
                .status();
            let _ = child.wait();
        }
    }

    /// The log of process `label` so far.
    pub fn log(&self, label: &str) -> String {
        std::fs::read_to_string(self.dir.join(format!("{label}.log"))).unwrap_or_default()
    }

    /// Takes `host`'s link to the router down or up (the router's side of its veth).
    pub fn link(&self, host: &str, up: bool) {
        let dev = self.veth(host, true);
        ip(&[
            "-n",
            &self.ns("r"),
            "link",
            "set",
            &dev,
            if up { "up" } else { "down" },
        ])
        .expect("ip link set");
    }

    /// Runs the probe process (the `netns::netns_probe_process` helper of this test binary) in
    /// `host` with `spec`, waits for it and returns its `PROBE` lines as JSON.
    pub fn probe(&self, host: &str, spec: &serde_json::Value) -> Vec<serde_json::Value> {
        let exe = std::env::current_exe().expect("test binary");
        let out = Command::new("ip")
            .args(["netns", "exec", &self.ns(host)])
            .arg(exe)
            .args([
                "netns::netns_probe_process",
                "--exact",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("LIGHTHOUSE_NETNS_PROBE", spec.to_string())
            .stdin(Stdio::null())
            .output()
            .expect("run the probe");
        let text = String::from_utf8_lossy(&out.stdout);
        let lines: Vec<serde_json::Value> = text
            .lines()
            .filter_map(|l| l.find("PROBE ").map(|i| &l[i + 6..]))
            .map(|l| serde_json::from_str(l).expect("probe JSON"))
            .collect();
        assert!(
            !lines.is_empty(),
            "probe printed nothing: {text}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        if lines
            .iter()
            .any(|l| l.get("open_error").is_some() || l.get("open_retried").is_some())
        {
            eprintln!(
                "probe in {host}: a session did not open at the first try; its zenoh warnings:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        lines
    }

    /// Every process's log, labelled (for a failing assertion's message).
    pub fn logs(&self) -> BTreeMap<String, String> {
        let mut logs = BTreeMap::new();
        if let Ok(dir) = std::fs::read_dir(&self.dir) {
            for entry in dir.flatten() {
                let path = entry.path();
                if path.extension().is_some_and(|e| e == "log") {
                    let text = std::fs::read_to_string(&path).unwrap_or_default();
                    let tail: String = text
                        .lines()
                        .rev()
                        .take(15)
                        .collect::<Vec<_>>()
                        .into_iter()
                        .rev()
                        .collect::<Vec<_>>()
                        .join("\n");
                    logs.insert(path.display().to_string(), tail);
                }
            }
        }
        logs
    }
}

impl Drop for Site {
    fn drop(&mut self) {
        for (_, child) in &mut self.children {
            let _ = child.kill();
            let _ = child.wait();
        }
        for host in &self.hosts {
            let _ = ip(&["netns", "del", &self.ns(host)]);
        }
    }
}
