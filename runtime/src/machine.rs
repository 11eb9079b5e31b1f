//! Facts about the machine: kernel, CPU, virtualization, clock source, the CPU time the
//! hypervisor stole (from /proc/stat), and the host settings that explain real-time results
//! ([`HostFacts`]: RT throttling, isolated cores, governor, CONFIG_HZ, preemption model).

use std::io::Read;

use serde::{Deserialize, Serialize};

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

/// Host settings that decide how a real-time loop fares, read once per run or bench.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostFacts {
    /// `/proc/sys/kernel/sched_rt_runtime_us` (−1: RT throttling off).
    pub sched_rt_runtime_us: Option<i64>,
    /// `/proc/sys/kernel/sched_rt_period_us`.
    pub sched_rt_period_us: Option<i64>,
    /// `isolcpus=` from /proc/cmdline, if given.
    pub isolcpus: Option<String>,
    /// `nohz_full=` from /proc/cmdline, if given.
    pub nohz_full: Option<String>,
    /// `rcu_nocbs=` from /proc/cmdline, if given.
    pub rcu_nocbs: Option<String>,
    /// The clock source.
    pub clocksource: String,
    /// cpu0's cpufreq governor, where the machine has cpufreq.
    pub governor: Option<String>,
    /// CONFIG_HZ from /proc/config.gz or /boot/config-$(uname -r), where readable.
    pub config_hz: Option<u32>,
    /// The preemption model: `none`, `voluntary`, `full`, `lazy` or `rt`, with `(dynamic)` when
    /// the kernel can switch it at boot (`preempt=` on the command line wins).
    pub preemption: String,
    /// Cumulative steal time of all CPUs at the start of the bench, s (/proc/stat).
    pub steal_s_before: Option<f64>,
    /// The same at its end.
    pub steal_s_after: Option<f64>,
}

impl HostFacts {
    /// Reads the facts now (steal_s_after stays empty until [`HostFacts::finish`]).
    pub fn read() -> Self {
        let cmdline = read_trimmed("/proc/cmdline").unwrap_or_default();
        let config = kernel_config();
        Self {
            sched_rt_runtime_us: read_trimmed("/proc/sys/kernel/sched_rt_runtime_us").and_then(|s| s.parse().ok()),
            sched_rt_period_us: read_trimmed("/proc/sys/kernel/sched_rt_period_us").and_then(|s| s.parse().ok()),
            isolcpus: cmdline_value(&cmdline, "isolcpus"),
            nohz_full: cmdline_value(&cmdline, "nohz_full"),
            rcu_nocbs: cmdline_value(&cmdline, "rcu_nocbs"),
            clocksource: clocksource(),
            governor: read_trimmed("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor"),
            config_hz: config.as_deref().and_then(|c| config_value(c, "CONFIG_HZ")).and_then(|v| v.parse().ok()),
            preemption: preemption_model(
                config.as_deref(),
                &cmdline,
                &read_trimmed("/proc/sys/kernel/version").unwrap_or_default(),
            ),
            steal_s_before: steal_seconds(),
            steal_s_after: None,
        }
    }

    /// Records the steal time at the end.
    pub fn finish(&mut self) {
        self.steal_s_after = steal_seconds();
    }

    /// Whether the kernel throttles SCHED_FIFO/RR tasks (runtime < period), and the share of
    /// each period they may run.
    pub fn rt_throttle_share(&self) -> Option<f64> {
        match (self.sched_rt_runtime_us, self.sched_rt_period_us) {
            (Some(r), Some(p)) if r >= 0 && p > 0 && r < p => Some(r as f64 / p as f64),
            _ => None,
        }
    }

    /// One line for the bench table's header.
    pub fn line(&self) -> String {
        let throttle = match (self.rt_throttle_share(), self.sched_rt_runtime_us, self.sched_rt_period_us) {
            (Some(_), Some(r), Some(p)) => format!("on ({r}/{p} µs)"),
            (None, Some(r), _) if r < 0 => "off".to_string(),
            (None, Some(r), Some(p)) => format!("off ({r}/{p} µs)"),
            _ => "unknown".to_string(),
        };
        let or = |v: &Option<String>| v.clone().unwrap_or_else(|| "-".into());
        format!(
            "host: RT throttling {throttle}; isolcpus {}, nohz_full {}, rcu_nocbs {}; clocksource {}; governor {}; CONFIG_HZ {}; preemption {}",
            or(&self.isolcpus),
            or(&self.nohz_full),
            or(&self.rcu_nocbs),
            self.clocksource,
            or(&self.governor),
            self.config_hz.map_or_else(|| "unknown".to_string(), |h| h.to_string()),
            self.preemption,
        )
    }
}

/// The warning for a configuration that RT throttling will stop: SCHED_FIFO tasks that never
/// sleep (spin) on every core the machine has, while runtime < period. The kernel then takes
/// the CPU from them for `period − runtime` of every period (50 ms of each second by default),
/// which shows as misses and tens of ms of lateness.
pub fn throttle_warning(host: &HostFacts, fifo: bool, spinning_cores: usize, cores: usize) -> Option<String> {
    let share = host.rt_throttle_share()?;
    (fifo && spinning_cores >= cores && cores > 0).then(|| {
        format!(
            "SCHED_FIFO with spinning on all {cores} cores while the kernel throttles real-time tasks to {:.0} % of each {} ms \
             (kernel.sched_rt_runtime_us = {}): expect stalls of {} ms every period; set it to -1 \
             (sysctl kernel.sched_rt_runtime_us=-1), leave a core free, or use --wait hybrid",
            100.0 * share,
            host.sched_rt_period_us.unwrap_or(0) / 1000,
            host.sched_rt_runtime_us.unwrap_or(0),
            (host.sched_rt_period_us.unwrap_or(0) - host.sched_rt_runtime_us.unwrap_or(0)) / 1000,
        )
    })
}

fn cmdline_value(cmdline: &str, key: &str) -> Option<String> {
    cmdline.split_whitespace().find_map(|w| w.strip_prefix(key)?.strip_prefix('=').map(str::to_string))
}

fn config_value<'a>(config: &'a str, key: &str) -> Option<&'a str> {
    config.lines().find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
}

/// The kernel's build configuration: /proc/config.gz (gzip), else /boot/config-<release>.
fn kernel_config() -> Option<String> {
    if let Ok(f) = std::fs::File::open("/proc/config.gz") {
        let mut text = String::new();
        if flate2::read::GzDecoder::new(f).read_to_string(&mut text).is_ok() {
            return Some(text);
        }
    }
    std::fs::read_to_string(format!("/boot/config-{}", kernel())).ok()
}

fn preemption_model(config: Option<&str>, cmdline: &str, version: &str) -> String {
    let set = |k: &str| config.and_then(|c| config_value(c, k)) == Some("y");
    let dynamic = set("CONFIG_PREEMPT_DYNAMIC") || version.contains("PREEMPT_DYNAMIC");
    let built = if set("CONFIG_PREEMPT_RT") || version.contains("PREEMPT_RT") {
        "rt"
    } else if set("CONFIG_PREEMPT_LAZY") {
        "lazy"
    } else if set("CONFIG_PREEMPT") {
        "full"
    } else if set("CONFIG_PREEMPT_VOLUNTARY") {
        "voluntary"
    } else if set("CONFIG_PREEMPT_NONE") {
        "none"
    } else if version.contains("PREEMPT") {
        "full"
    } else {
        "unknown"
    };
    match (dynamic, cmdline_value(cmdline, "preempt")) {
        (true, Some(boot)) => format!("{boot} (dynamic, preempt={boot} on the command line)"),
        (true, None) => format!("{built} (dynamic)"),
        (false, _) => built.to_string(),
    }
}

/// Cumulative steal time over all CPUs, s (USER_HZ = 100 ticks per second on Linux).
fn steal_seconds() -> Option<f64> {
    CpuTimes::now().map(|c| c.steal as f64 / 100.0)
}

/// The clock's resolution as this process sees it: the median step between two consecutive
/// CLOCK_MONOTONIC reads that differ, ns (at least 1). A time difference of a few of these is
/// at the limit of what the clock can tell apart.
pub fn clock_resolution_ns() -> u64 {
    const READS: usize = 10_001;
    let mut t = Vec::with_capacity(READS);
    for _ in 0..READS {
        t.push(crate::rt::now_ns());
    }
    let mut steps: Vec<u64> = t.windows(2).map(|w| w[1] - w[0]).filter(|&d| d > 0).collect();
    if steps.is_empty() {
        return 1;
    }
    let mid = steps.len() / 2;
    *steps.select_nth_unstable(mid).1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_facts_parse_the_command_line_and_config() {
        let cmd = "console=ttyS0 isolcpus=2,3 nohz_full=2-3 quiet rcu_nocbs=2-3";
        assert_eq!(cmdline_value(cmd, "isolcpus").as_deref(), Some("2,3"));
        assert_eq!(cmdline_value(cmd, "nohz_full").as_deref(), Some("2-3"));
        assert_eq!(cmdline_value(cmd, "rcu_nocbs").as_deref(), Some("2-3"));
        assert_eq!(cmdline_value(cmd, "preempt"), None);
        let cfg = "CONFIG_HZ_250=y\nCONFIG_HZ=250\nCONFIG_PREEMPT_NONE=y\n# CONFIG_PREEMPT is not set\nCONFIG_PREEMPT_DYNAMIC=y\n";
        assert_eq!(config_value(cfg, "CONFIG_HZ"), Some("250"));
        assert_eq!(preemption_model(Some(cfg), cmd, "#1 SMP PREEMPT_DYNAMIC"), "none (dynamic)");
        assert_eq!(preemption_model(Some(cfg), "preempt=full", ""), "full (dynamic, preempt=full on the command line)");
        assert_eq!(preemption_model(Some("CONFIG_PREEMPT_RT=y\n"), "", ""), "rt");
        assert_eq!(preemption_model(None, "", "#1 SMP PREEMPT"), "full");
    }

    #[test]
    fn throttling_warns_only_for_fifo_spinning_on_every_core() {
        let mut h = HostFacts::read();
        h.sched_rt_runtime_us = Some(950_000);
        h.sched_rt_period_us = Some(1_000_000);
        assert_eq!(h.rt_throttle_share(), Some(0.95));
        let w = throttle_warning(&h, true, 2, 2).expect("a warning");
        assert!(w.contains("95 %") && w.contains("50 ms"), "{w}");
        assert!(throttle_warning(&h, true, 1, 2).is_none(), "a free core");
        assert!(throttle_warning(&h, false, 2, 2).is_none(), "not SCHED_FIFO");
        h.sched_rt_runtime_us = Some(-1);
        assert!(throttle_warning(&h, true, 2, 2).is_none(), "throttling off");
        assert!(h.line().contains("RT throttling off"), "{}", h.line());
    }

    #[test]
    fn this_machine_s_facts_are_read() {
        let h = HostFacts::read();
        // Every Linux kernel has these two files and a clock source.
        assert!(h.sched_rt_period_us.is_some());
        assert_ne!(h.clocksource, "unknown");
        assert!(h.steal_s_before.is_some());
    }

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
