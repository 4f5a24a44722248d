//! The machine a run or a bench ran on, as `metrics.json` and every bench document report it.

use serde::{Deserialize, Serialize};

/// The machine, as `metrics.json` and every bench document report it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hardware {
    /// `model name` of /proc/cpuinfo (e.g. "Intel(R) Xeon(R) Processor").
    pub cpu: String,
    /// Online logical CPUs.
    pub cores: usize,
    /// Logical CPUs this process may run on (its affinity mask).
    pub usable_cores: usize,
    /// `uname -sr`, e.g. "Linux 6.18.44".
    pub kernel: String,
    /// A hypervisor was detected (the `hypervisor` CPU flag of /proc/cpuinfo, or a DMI vendor that
    /// names one).
    pub virtualized: bool,
    /// The hypervisor's vendor when it says so (CPUID leaf 0x40000000, e.g. "KVMKVMKVM", or DMI).
    pub hypervisor: Option<String>,
    /// MemTotal of /proc/meminfo.
    pub memory_gib: Option<f64>,
}

impl Hardware {
    /// One line for a table's title: "2 × Intel(R) Xeon(R) Processor (Linux 6.18),
    /// virtualized (KVMKVMKVM)".
    pub fn summary(&self) -> String {
        format!(
            "{} × {} ({}), {}{}",
            self.cores,
            self.cpu,
            self.kernel,
            if self.virtualized {
                "virtualized"
            } else {
                "bare metal"
            },
            self.hypervisor
                .as_deref()
                .map(|v| format!(" ({v})"))
                .unwrap_or_default()
        )
    }
}

/// Describe this machine. Never fails: unknown fields are "unknown" / None.
pub fn detect() -> Hardware {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpu = cpuinfo
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            (k.trim() == "model name").then(|| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    let flag_hypervisor = cpuinfo.lines().any(|l| {
        l.split_once(':').is_some_and(|(k, v)| {
            k.trim() == "flags" && v.split_whitespace().any(|f| f == "hypervisor")
        })
    });
    // SAFETY: sysconf has no preconditions.
    let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    let cores = if online > 0 {
        online as usize
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    };
    let dmi = dmi_hypervisor();
    let hypervisor = cpuid_hypervisor()
        .filter(|_| flag_hypervisor)
        .or_else(|| dmi.clone());
    Hardware {
        cpu,
        cores,
        usable_cores: shoal_processes::affinity::allowed_cpus().len().max(1),
        kernel: kernel(),
        virtualized: flag_hypervisor || dmi.is_some(),
        hypervisor,
        memory_gib: mem_total_gib(),
    }
}

fn kernel() -> String {
    // SAFETY: uname fills the struct we own; its fields are NUL-terminated C strings.
    unsafe {
        let mut u: libc::utsname = std::mem::zeroed();
        if libc::uname(&mut u) == 0 {
            let s = |f: &[libc::c_char]| {
                std::ffi::CStr::from_ptr(f.as_ptr())
                    .to_string_lossy()
                    .into_owned()
            };
            return format!("{} {}", s(&u.sysname), s(&u.release));
        }
    }
    std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| format!("Linux {}", s.trim()))
        .unwrap_or_else(|_| "unknown".into())
}

/// A hypervisor named by DMI (absent on e.g. Firecracker guests, which have no DMI).
fn dmi_hypervisor() -> Option<String> {
    const KNOWN: [&str; 9] = [
        "QEMU",
        "KVM",
        "VMware",
        "VirtualBox",
        "innotek",
        "Xen",
        "Microsoft Corporation",
        "Amazon EC2",
        "Google",
    ];
    for f in ["sys_vendor", "product_name", "bios_vendor"] {
        if let Ok(v) = std::fs::read_to_string(format!("/sys/class/dmi/id/{f}")) {
            let v = v.trim();
            if KNOWN.iter().any(|k| v.contains(k)) {
                return Some(v.to_string());
            }
        }
    }
    None
}

#[cfg(target_arch = "x86_64")]
fn cpuid_hypervisor() -> Option<String> {
    // SAFETY: CPUID exists on every x86_64 CPU; leaf 0x40000000 is reserved for hypervisors and
    // returns zeros or garbage (filtered below) on bare metal. (`__cpuid` is safe in newer
    // compilers, hence the allow.)
    #[allow(unused_unsafe)]
    let r = unsafe { core::arch::x86_64::__cpuid(0x4000_0000) };
    let mut b = Vec::with_capacity(12);
    for w in [r.ebx, r.ecx, r.edx] {
        b.extend_from_slice(&w.to_le_bytes());
    }
    let s: String = b
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as char)
        .collect();
    (!s.is_empty() && s.chars().all(|c| c.is_ascii_graphic())).then_some(s)
}

#[cfg(not(target_arch = "x86_64"))]
fn cpuid_hypervisor() -> Option<String> {
    None
}

fn mem_total_gib() -> Option<f64> {
    let m = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kb: f64 = m
        .lines()
        .find(|l| l.starts_with("MemTotal:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some((kb / (1024.0 * 1024.0) * 10.0).round() / 10.0)
}
