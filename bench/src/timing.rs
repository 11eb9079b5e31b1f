//! How long a case runs and on which schedule: the amount of a case, the ticks and the period
//! at a rate, and the deadline a tick is judged by.

/// How long each case runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Amount {
    /// A number of ticks (round trips for the ping-pongs).
    Ticks(u64),
    /// Seconds.
    Duration(f64),
}

/// Ticks of a paced case at `rate_hz`.
pub fn ticks_at(amount: Amount, rate_hz: u32) -> u64 {
    match amount {
        Amount::Ticks(n) => n,
        Amount::Duration(s) => ((s * f64::from(rate_hz)).round() as u64).max(1),
    }
}

/// The tick period at `rate_hz`, ns (as `plant-proc` rounds it).
pub fn period_ns(rate_hz: u32) -> u64 {
    (1e9 / f64::from(rate_hz)).round() as u64
}

/// The deadline after the ideal tick start at `rate_hz`: the scenario's
/// `[realtime] deadline_us`, else `plant-proc`'s default with its 5 µs floor for its own work:
/// `max(period − 5 µs, period / 2)`.
pub fn deadline_ns(rate_hz: u32, configured_us: Option<f64>) -> u64 {
    let period = period_ns(rate_hz);
    match configured_us {
        Some(us) => ((us * 1e3).round() as u64).min(period),
        None => period.saturating_sub(5_000).max(period / 2),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_and_periods() {
        assert_eq!(ticks_at(Amount::Duration(0.5), 1000), 500);
        assert_eq!(ticks_at(Amount::Ticks(7), 1000), 7);
        assert_eq!(period_ns(3000), 333_333);
    }

    #[test]
    fn deadlines_follow_plant_proc() {
        assert_eq!(deadline_ns(1000, None), 995_000);
        assert_eq!(deadline_ns(200_000, None), 2_500);
        assert_eq!(deadline_ns(1000, Some(800.0)), 800_000);
        assert_eq!(deadline_ns(1000, Some(5000.0)), 1_000_000);
    }
}
