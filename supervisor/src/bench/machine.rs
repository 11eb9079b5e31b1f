//! Facts about the machine: kernel, CPU, virtualization, clock source and the CPU time the
//! hypervisor stole (from /proc/stat).

fn read_trimmed(path: &str) -> Option<String> {
    std::fs::read_to_string(path).ok().map(|s| s.trim().to_string()).filter(|s| !s.is_empty())
}

/// `uname -r`.
pub fn kernel() -> String {
    read_trimmed("/proc/sys/kernel/osrelease").unwrap_or_else(|| "unknown".into())
}

/// The first `model name` of /proc/cpuinfo (or another field naming the CPU).
pub fn cpu_model() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    for key in ["model name", "Model", "cpu model", "Hardware"] {
        if let Some(v) = info.lines().find_map(|l| {
            let (k, v) = l.split_once(':')?;
            (k.trim() == key).then(|| v.trim().to_string())
        }) {
            if !v.is_empty() {
                return v;
            }
        }
    }
    "unknown".into()
}

/// The hypervisor, if the CPU says it runs under one.
pub fn virtualization() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let flagged = info.lines().any(|l| l.starts_with("flags") && l.split_whitespace().any(|f| f == "hypervisor"));
    if !flagged {
        return "none detected".into();
    }
    let vendor = read_trimmed("/sys/class/dmi/id/sys_vendor")
        .or_else(|| read_trimmed("/sys/class/dmi/id/product_name"))
        .unwrap_or_else(|| "unknown vendor".into());
    format!("virtual machine ({vendor})")
}

/// The current clock source.
pub fn clocksource() -> String {
    read_trimmed("/sys/devices/system/clocksource/clocksource0/current_clocksource").unwrap_or_else(|| "unknown".into())
}

/// The aggregate `cpu` line of /proc/stat: (steal, total) in clock ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CpuTimes {
    steal: u64,
    total: u64,
}

impl CpuTimes {
    /// Reads /proc/stat now (None where it is missing or has no steal column).
    pub fn now() -> Option<Self> {
        let stat = std::fs::read_to_string("/proc/stat").ok()?;
        Self::parse(stat.lines().find(|l| l.starts_with("cpu "))?)
    }

    fn parse(line: &str) -> Option<Self> {
        let v: Vec<u64> = line.split_whitespace().skip(1).map(|x| x.parse().ok()).collect::<Option<_>>()?;
        // user nice system idle iowait irq softirq steal [guest guest_nice] (guests are
        // already counted in user and nice).
        let steal = *v.get(7)?;
        let total = v.iter().take(8).sum();
        Some(Self { steal, total })
    }

    /// The share of CPU time stolen between `self` and `later`, %.
    pub fn steal_pct_until(&self, later: &CpuTimes) -> Option<f64> {
        let total = later.total.checked_sub(self.total)?;
        let steal = later.steal.checked_sub(self.steal)?;
        (total > 0).then(|| 100.0 * steal as f64 / total as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steal_is_the_eighth_column() {
        let a = CpuTimes::parse("cpu  100 0 50 800 10 0 0 40 0 0").unwrap();
        let b = CpuTimes::parse("cpu  200 0 100 1600 20 0 0 80 0 0").unwrap();
        let pct = a.steal_pct_until(&b).unwrap();
        assert!((pct - 4.0).abs() < 1e-12, "{pct}");
        assert!(CpuTimes::parse("cpu  1 2 3").is_none());
        assert!(!kernel().is_empty());
    }
}
