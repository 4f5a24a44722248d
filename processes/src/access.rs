//! Who may reach a run opened to the network (`shoal run --listen`, docs/protocol.md §8.4): one
//! zenoh user for taps and one per external vehicle, each with a fresh random password. The
//! orchestrator prints them for the joining side; the bridge admits nobody else, and lets each
//! user touch only its own keys.

use std::io::{Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

/// A zenoh user name and its password, given as `user:password` (`--secret`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Credential {
    /// `tap`, or `vehicle-<node id>`.
    pub user: String,
    /// 32 hex digits from the kernel's random source.
    pub password: String,
}

/// The user of every tap.
pub const TAP_USER: &str = "tap";

/// The user of vehicle `id`'s agent.
pub fn vehicle_user(id: u32) -> String {
    format!("vehicle-{id}")
}

/// The vehicle a user may drive, if it is a vehicle's user.
pub fn vehicle_of(user: &str) -> Option<u32> {
    user.strip_prefix("vehicle-")?.parse().ok()
}

impl Credential {
    /// `user` with a fresh password.
    pub fn new(user: &str) -> std::io::Result<Self> {
        let mut bytes = [0u8; 16];
        std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
        Ok(Self {
            user: user.to_string(),
            password: bytes.iter().map(|b| format!("{b:02x}")).collect(),
        })
    }

    /// Read back from `user:password`.
    pub fn parse(secret: &str) -> Result<Self, String> {
        match secret.split_once(':') {
            Some((u, p)) if !u.is_empty() && !p.is_empty() => Ok(Self {
                user: u.to_string(),
                password: p.to_string(),
            }),
            _ => Err(format!(
                "{secret:?} is not a secret of the form user:password (the run prints them)"
            )),
        }
    }
}

impl std::fmt::Display for Credential {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.user, self.password)
    }
}

/// What `shoal run --listen` opens: the endpoint and everybody admitted there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Listen {
    /// The zenoh endpoint, e.g. `tcp/127.0.0.1:7447`.
    pub endpoint: String,
    /// The taps' credential.
    pub tap: Credential,
    /// Each external vehicle's: (node id, credential).
    pub vehicles: Vec<(u32, Credential)>,
}

impl Listen {
    /// Fresh credentials for the taps and for every vehicle of `external`.
    pub fn new(endpoint: &str, external: &[u32]) -> std::io::Result<Self> {
        Ok(Self {
            endpoint: endpoint.to_string(),
            tap: Credential::new(TAP_USER)?,
            vehicles: external
                .iter()
                .map(|&id| Ok((id, Credential::new(&vehicle_user(id))?)))
                .collect::<std::io::Result<_>>()?,
        })
    }

    /// The credential of vehicle `id`, if it is external.
    pub fn vehicle(&self, id: u32) -> Option<&Credential> {
        self.vehicles.iter().find(|(v, _)| *v == id).map(|(_, c)| c)
    }

    /// Write zenoh's user-password dictionary (`user:password` lines) to `path`, readable by its
    /// owner only; it must not exist yet.
    pub(crate) fn write_users(&self, path: &Path) -> std::io::Result<()> {
        let mut f = std::fs::File::options()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(path)?;
        for c in std::iter::once(&self.tap).chain(self.vehicles.iter().map(|(_, c)| c)) {
            writeln!(f, "{c}")?;
        }
        f.sync_all()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_user_gets_its_own_password_and_reads_back_from_its_secret() {
        let l = Listen::new("tcp/127.0.0.1:7447", &[2, 4]).expect("urandom");
        assert_eq!(l.tap.user, "tap");
        assert_eq!(l.vehicle(4).map(|c| c.user.as_str()), Some("vehicle-4"));
        assert_eq!(l.vehicle(3), None);
        let passwords = [&l.tap, &l.vehicles[0].1, &l.vehicles[1].1].map(|c| c.password.clone());
        assert!(passwords.iter().all(|p| p.len() == 32));
        assert!(passwords[0] != passwords[1] && passwords[1] != passwords[2]);
        let secret = l.vehicles[0].1.to_string();
        assert_eq!(Credential::parse(&secret), Ok(l.vehicles[0].1.clone()));
        assert_eq!(vehicle_of("vehicle-12"), Some(12));
        assert_eq!(vehicle_of("tap"), None);
        assert!(Credential::parse("nopassword").is_err());
        assert!(Credential::parse(":x").is_err());
    }

    #[test]
    fn the_dictionary_is_the_owners_alone_and_never_overwritten() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile_dir();
        let path = dir.join("users");
        let l = Listen::new("tcp/127.0.0.1:7447", &[2]).expect("urandom");
        l.write_users(&path).expect("written");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(text, format!("{}\n{}\n", l.tap, l.vehicles[0].1));
        let mode = std::fs::metadata(&path).expect("meta").permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        assert!(
            l.write_users(&path).is_err(),
            "an existing file was overwritten"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn tempfile_dir() -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("shoal-access-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir
    }
}
