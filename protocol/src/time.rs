//! Lockstep time. Tick k starts at t_k = k·dt, always computed as `k as f64 * dt` so that every
//! process and both engines agree on the same f64.

/// t_k = k·dt.
#[inline]
pub fn tick_time(k: u64, dt: f64) -> f64 {
    k as f64 * dt
}

/// The first tick k with t_k ≥ t (docs/design.md §3: a fault takes effect at the first tick with t_k ≥ at_s).
pub fn first_tick_at_or_after(t: f64, dt: f64) -> u64 {
    if t <= 0.0 {
        return 0;
    }
    let mut k = ((t / dt).floor() as u64).saturating_sub(1);
    while tick_time(k, dt) < t {
        k += 1;
    }
    k
}

/// t_k as a person writes it: the shortest decimal that is still the start of tick k
/// (`first_tick_at_or_after` of it gives k back), so that 1824 × 0.01 prints as 18.24, not
/// 18.240000000000002, and a file that records it replays on the same tick.
pub fn tick_seconds(k: u64, dt: f64) -> f64 {
    let exact = tick_time(k, dt);
    for decimals in 0..=12 {
        let scale = 10f64.powi(decimals);
        let v = (exact * scale).round() / scale;
        if (v - exact).abs() <= 1e-6 * dt && first_tick_at_or_after(v, dt) == k {
            return v;
        }
    }
    exact
}

/// Number of ticks in `duration` (duration must be a multiple of dt up to rounding).
pub fn tick_count(duration: f64, dt: f64) -> u64 {
    (duration / dt).round() as u64
}

/// Ticks in a period that should be a multiple of dt: max(1, round(period/dt)).
pub fn period_ticks(period: f64, dt: f64) -> u64 {
    ((period / dt).round() as u64).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_tick_matches_definition() {
        let dt = 0.01;
        for &t in &[0.0, 0.005, 0.01, 0.3, 1.0, 300.0, 500.0, 799.995, 123.456] {
            let k = first_tick_at_or_after(t, dt);
            assert!(tick_time(k, dt) >= t, "t={t} k={k}");
            if k > 0 {
                assert!(tick_time(k - 1, dt) < t, "t={t} k={k}");
            }
        }
        assert_eq!(first_tick_at_or_after(300.0, dt), 30000);
        assert_eq!(tick_count(800.0, 0.01), 80000);
    }

    #[test]
    fn tick_seconds_are_short_and_land_on_their_tick() {
        assert_eq!(tick_time(1824, 0.01), 18.240000000000002);
        assert_eq!(tick_seconds(1824, 0.01), 18.24);
        assert_eq!(tick_seconds(0, 0.01), 0.0);
        assert_eq!(tick_seconds(7, 0.25), 1.75);
        for dt in [0.01, 0.003, 0.1, 0.02, 1.0 / 3.0] {
            for k in (0..200_000u64).step_by(7) {
                let v = tick_seconds(k, dt);
                assert_eq!(first_tick_at_or_after(v, dt), k, "dt {dt} k {k}: {v}");
                assert!((v - tick_time(k, dt)).abs() <= 1e-6 * dt);
            }
        }
    }
}
