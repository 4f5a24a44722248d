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
    /// Create `shoal-<tag>` with the pair `shv<n>a` (here, 10.232.<n>.1/24) and `shv<n>b`
    /// (there, .2), both up, and loopback up inside. The error is the failing `ip` command and
    /// what it said.
    pub fn create(tag: &str) -> Result<Self, String> {
        let n = std::process::id() % 250 + 1;
        let name = format!("shoal-{tag}-{}", std::process::id());
        let (host, peer) = (format!("shv{n}a"), format!("shv{n}b"));
        let host_ip = format!("10.232.{n}.1");
        let ns = Self {
            name: name.clone(),
            host_ip: host_ip.clone(),
        };
        let (host_cidr, peer_cidr) = (format!("{host_ip}/24"), format!("10.232.{n}.2/24"));
        let steps: [&[&str]; 8] = [
            &["netns", "add", &name],
            &["link", "add", &host, "type", "veth", "peer", "name", &peer],
            &["link", "set", &peer, "netns", &name],
            &["addr", "add", &host_cidr, "dev", &host],
            &["link", "set", &host, "up"],
            &[
                "netns", "exec", &name, "ip", "addr", "add", &peer_cidr, "dev", &peer,
            ],
            &["netns", "exec", &name, "ip", "link", "set", &peer, "up"],
            &["netns", "exec", &name, "ip", "link", "set", "lo", "up"],
        ];
        for step in steps {
            let out = Command::new("ip")
                .args(step)
                .output()
                .map_err(|e| format!("ip {}: {e}", step.join(" ")))?;
            if !out.status.success() {
                return Err(format!(
                    "ip {}: {}",
                    step.join(" "),
                    String::from_utf8_lossy(&out.stderr).trim()
                ));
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
