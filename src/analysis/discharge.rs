//! Discharge counting and the discharge rate `W` (docs/PHYSICS.md §5): slope of discharged mass
//! against time over the steady window, with a standard error from block averaging
//! (Flyvbjerg & Petersen 1989) that accounts for the correlation of the flux, and a
//! status that says when no steady window exists.

use serde::{Deserialize, Serialize};

/// Discharged mass events: `(time since the orifice opened (s), mass (kg))`, in time order.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DischargeCounter {
    pub events: Vec<(f64, f64)>,
}

impl DischargeCounter {
    pub fn record(&mut self, time: f64, mass: f64) {
        debug_assert!(self.events.last().is_none_or(|e| e.0 <= time));
        self.events.push((time, mass));
    }

    pub fn count(&self) -> usize {
        self.events.len()
    }

    // `fold(0.0, ..)` rather than `sum()`: an empty f64 sum is -0.0, which would
    // print as "-0" in the CSV.
    pub fn total_mass(&self) -> f64 {
        self.events.iter().fold(0.0, |m, e| m + e.1)
    }

    /// Mass discharged up to and including time `t`.
    pub fn mass_until(&self, t: f64) -> f64 {
        self.events
            .iter()
            .take_while(|e| e.0 <= t)
            .fold(0.0, |m, e| m + e.1)
    }

    /// Rate over the window `(t - width, t]` (kg/s).
    pub fn sliding_rate(&self, t: f64, width: f64) -> f64 {
        let start = (t - width).max(0.0);
        let span = t - start;
        if span <= 0.0 {
            return 0.0;
        }
        let mass = self
            .events
            .iter()
            .filter(|e| e.0 > start && e.0 <= t)
            .fold(0.0, |m, e| m + e.1);
        mass / span
    }

    pub fn last_time(&self) -> Option<f64> {
        self.events.last().map(|e| e.0)
    }
}

/// Whether a steady discharge rate could be measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowStatus {
    /// A steady window exists; `rate` is meaningful.
    Steady,
    /// The flow stopped with particles left: the orifice jammed (arching).
    Jammed,
    /// Too few events or blocks in the window to measure a rate.
    TooShort,
    /// The two halves of the window disagree beyond their errors.
    Unsteady,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RateEstimate {
    pub status: FlowStatus,
    /// `W` (kg/s), least-squares slope of cumulative mass over the window.
    pub rate: Option<f64>,
    /// Standard error of `W` (kg/s), block-averaged.
    pub standard_error: Option<f64>,
    pub window_start: f64,
    pub window_end: f64,
    pub events_in_window: usize,
    /// Rates over the first and second halves of the window (kg/s).
    pub first_half_rate: Option<f64>,
    pub second_half_rate: Option<f64>,
    /// Block length (s) at which the error estimate was taken.
    pub block_length: Option<f64>,
}

/// Fewest blocks a block-averaging level needs for its error estimate to count.
pub const MIN_BLOCKS: usize = 8;
/// Fewest discharged particles in the window for a rate.
pub const MIN_EVENTS: usize = 20;

/// Standard error of the mean of a correlated series by repeated pairwise blocking:
/// the estimate rises with block size until blocks decorrelate, then plateaus; take
/// the largest estimate among levels with at least [`MIN_BLOCKS`] blocks (conservative).
/// Returns `(error, block size in samples)`.
pub fn block_standard_error(series: &[f64]) -> Option<(f64, usize)> {
    let mut level: Vec<f64> = series.to_vec();
    let mut block = 1;
    let mut best: Option<(f64, usize)> = None;
    while level.len() >= MIN_BLOCKS {
        let n = level.len() as f64;
        let mean = level.iter().sum::<f64>() / n;
        let var = level.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let err = (var / n).sqrt();
        if best.is_none_or(|(b, _)| err > b) {
            best = Some((err, block));
        }
        level = level.chunks_exact(2).map(|c| 0.5 * (c[0] + c[1])).collect();
        block *= 2;
    }
    best
}

/// Least-squares slope of `y(x)`.
fn slope(points: &[(f64, f64)]) -> Option<f64> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// Discharge rate over `[start, end]` from events binned at `bin` seconds.
/// `jammed` comes from the run (flow stopped with particles left) and overrides.
pub fn estimate_rate(
    counter: &DischargeCounter,
    start: f64,
    end: f64,
    bin: f64,
    jammed: bool,
) -> RateEstimate {
    let events: Vec<(f64, f64)> = counter
        .events
        .iter()
        .copied()
        .filter(|e| e.0 > start && e.0 <= end)
        .collect();
    let mut estimate = RateEstimate {
        status: FlowStatus::TooShort,
        rate: None,
        standard_error: None,
        window_start: start,
        window_end: end,
        events_in_window: events.len(),
        first_half_rate: None,
        second_half_rate: None,
        block_length: None,
    };
    if jammed {
        estimate.status = FlowStatus::Jammed;
        return estimate;
    }
    let bins = ((end - start) / bin).floor() as usize;
    if events.len() < MIN_EVENTS || bins < MIN_BLOCKS {
        return estimate;
    }
    let width = (end - start) / bins as f64;
    let mut flux = vec![0.0; bins];
    for (t, m) in &events {
        let k = (((t - start) / width).ceil() as usize).clamp(1, bins) - 1;
        flux[k] += m / width;
    }
    // Cumulative mass at the bin edges for the slope.
    let mut cumulative = vec![(start, 0.0)];
    let mut total = 0.0;
    for (k, f) in flux.iter().enumerate() {
        total += f * width;
        cumulative.push((start + (k + 1) as f64 * width, total));
    }
    let rate = slope(&cumulative);
    let error = block_standard_error(&flux);
    let half = bins / 2;
    let first: f64 = flux[..half].iter().sum::<f64>() / half as f64;
    let second: f64 = flux[half..].iter().sum::<f64>() / (bins - half) as f64;
    estimate.rate = rate;
    estimate.standard_error = error.map(|e| e.0);
    estimate.block_length = error.map(|e| e.1 as f64 * width);
    estimate.first_half_rate = Some(first);
    estimate.second_half_rate = Some(second);
    let half_errors = (
        block_standard_error(&flux[..half]).map(|e| e.0),
        block_standard_error(&flux[half..]).map(|e| e.0),
    );
    let disagree = match half_errors {
        (Some(a), Some(b)) => (first - second).abs() > 3.0 * (a * a + b * b).sqrt(),
        _ => false,
    };
    estimate.status = if rate.is_some_and(|r| r > 0.0) && !disagree {
        FlowStatus::Steady
    } else {
        FlowStatus::Unsteady
    };
    estimate
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Poisson stream of rate lambda: W within a few standard errors of lambda*m,
    /// and the error near sqrt(lambda/T)*m.
    #[test]
    fn poisson_stream_rate_and_error() {
        let mut s = 99u64;
        let mut uniform = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (lambda, m, duration) = (400.0, 2e-4, 20.0);
        let mut c = DischargeCounter::default();
        let mut t = 0.0;
        loop {
            t += -uniform().ln() / lambda;
            if t > duration {
                break;
            }
            c.record(t, m);
        }
        let r = estimate_rate(&c, 0.0, duration, 0.01, false);
        assert_eq!(r.status, FlowStatus::Steady);
        let expected_err = (lambda / duration).sqrt() * m;
        let err = r.standard_error.unwrap();
        assert!(
            (err / expected_err - 1.0).abs() < 0.5,
            "err {err} vs {expected_err}"
        );
        assert!((r.rate.unwrap() - lambda * m).abs() < 4.0 * err, "{r:?}");
    }

    #[test]
    fn too_few_events_is_too_short_and_jam_overrides() {
        let mut c = DischargeCounter::default();
        for k in 0..5 {
            c.record(0.1 * k as f64, 1.0);
        }
        assert_eq!(
            estimate_rate(&c, 0.0, 1.0, 0.01, false).status,
            FlowStatus::TooShort
        );
        assert_eq!(
            estimate_rate(&c, 0.0, 1.0, 0.01, true).status,
            FlowStatus::Jammed
        );
    }

    /// A flux that doubles halfway is flagged unsteady.
    #[test]
    fn rate_change_is_unsteady() {
        let mut c = DischargeCounter::default();
        let mut t = 0.0;
        while t < 10.0 {
            t += if t < 5.0 { 0.01 } else { 0.005 };
            c.record(t, 1.0);
        }
        assert_eq!(
            estimate_rate(&c, 0.0, 10.0, 0.05, false).status,
            FlowStatus::Unsteady
        );
    }
}
