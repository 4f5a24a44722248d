//! A network namespace joined to this one by a veth pair: a remote agent started in it
//! (`ip netns exec NAME …`) reaches the run only over the network. `shoal bench taps` measures
//! the zenoh hop over it. Needs root and `ip`; removed (with its end of the pair, and so ours)
//! on drop.

use std::process::Command;

/// The namespace and the two ends' addresses.
#[derive(Debug)]
pub struct VethNamespace {
    /// `ip netns` name.
    pub name: String,
    /// This namespace's end, where a run listens.
    pub host_ip: String,
}

impl VethNamespace {
    /// Create `shoal-<tag>-<pid>` with the pair `shv<n>a` (here, 10.232.<n>.1/24) and `shv<n>b`
    /// (there, .2), both up, and loopback up inside. n is the first of 1..=250, from the process
    /// id on, whose pair another process has not taken. The error is the failing `ip` command
    /// and what it said.
    pub fn create(tag: &str) -> Result<Self, String> {
        let name = format!("shoal-{tag}-{}", std::process::id());
        let first = std::process::id() % 250;
        let mut last_err = String::from("every veth pair shv1a … shv250a is taken");
        for i in 0..250 {
            let n = (first + i) % 250 + 1;
            if std::path::Path::new(&format!("/sys/class/net/shv{n}a")).exists() {
                continue;
            }
            match Self::create_with(&name, n) {
                Ok(ns) => return Ok(ns),
                // Taken between the look and the `ip link add`: the next one.
                Err((true, e)) => last_err = e,
                Err((false, e)) => return Err(e),
            }
        }
        Err(last_err)
    }

    /// [`create`](Self::create) with pair n; the error says whether the pair was taken.
    fn create_with(name: &str, n: u32) -> Result<Self, (bool, String)> {
        let (host, peer) = (format!("shv{n}a"), format!("shv{n}b"));
        let host_ip = format!("10.232.{n}.1");
        // Dropped on a failure: the namespace goes, and with it whatever end of the pair it got.
        let ns = Self {
            name: name.to_string(),
            host_ip: host_ip.clone(),
        };
        let (host_cidr, peer_cidr) = (format!("{host_ip}/24"), format!("10.232.{n}.2/24"));
        let steps: [&[&str]; 8] = [
            &["netns", "add", name],
            &["link", "add", &host, "type", "veth", "peer", "name", &peer],
            &["link", "set", &peer, "netns", name],
            &["addr", "add", &host_cidr, "dev", &host],
            &["link", "set", &host, "up"],
            &[
                "netns", "exec", name, "ip", "addr", "add", &peer_cidr, "dev", &peer,
            ],
            &["netns", "exec", name, "ip", "link", "set", &peer, "up"],
            &["netns", "exec", name, "ip", "link", "set", "lo", "up"],
        ];
        for (i, step) in steps.iter().enumerate() {
            let out = Command::new("ip")
                .args(*step)
                .output()
                .map_err(|e| (false, format!("ip {}: {e}", step.join(" "))))?;
            if !out.status.success() {
                let said = String::from_utf8_lossy(&out.stderr).trim().to_string();
                let taken = i == 1 && said.contains("exists");
                if i == 2 {
                    // The pair was made but never reached the namespace, whose removal would
                    // take it along: remove it here.
                    let _ = Command::new("ip").args(["link", "delete", &host]).output();
                }
                return Err((taken, format!("ip {}: {said}", step.join(" "))));
            }
        }
        Ok(ns)
    }

    /// The argv prefix that runs a command inside.
    pub fn exec_prefix(&self) -> [String; 4] {
        ["ip", "netns", "exec", &self.name].map(String::from)
    }
}

impl Drop for VethNamespace {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["netns", "delete", &self.name])
            .output();
    }
}
