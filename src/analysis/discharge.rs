//! Discharge counting and the discharge rate `W` (docs/PHYSICS.md §5): the mean mass flux
//! over the steady window (discharged mass / window length), with the standard error
//! of that same mean from block averaging (Flyvbjerg & Petersen 1989), which accounts
//! for the correlation of the flux. The estimate carries its whole blocking curve
//! (error against block length, with each level's own uncertainty), whether that curve
//! reached its plateau, a drift test over the window, and a status that says when no
//! steady window exists.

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

/// One level of the blocking curve: the standard error of the mean flux estimated
/// from `blocks` block means of `block_length` seconds each.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlockLevel {
    pub block_length: f64,
    pub blocks: usize,
    pub standard_error: f64,
    /// The statistical uncertainty of `standard_error` itself, `e / sqrt(2 (n - 1))`
    /// for `n` independent blocks (Flyvbjerg & Petersen 1989, eq. 28).
    pub uncertainty: f64,
}

/// A linear trend of the flux over the window: `q(t) = W (1 + s (t - t_mid) / T)`, so
/// `relative_change` is the change of the flux across the whole window as a fraction
/// of W. Its standard error is the least-squares one scaled by the flux's statistical
/// inefficiency (block error over naive error, squared), so that it holds for a
/// correlated flux; `z` is their ratio.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Drift {
    pub relative_change: f64,
    pub standard_error: f64,
    pub z: f64,
}

/// |z| of the drift beyond which a window is unsteady (two-sided p < 0.003, as the
/// halves test's 3 sigma).
pub const DRIFT_Z_LIMIT: f64 = 3.0;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RateEstimate {
    pub status: FlowStatus,
    /// `W` (kg/s): the mean mass flux over the window, discharged mass / window length.
    pub rate: Option<f64>,
    /// Standard error of `W` (kg/s): the largest of the blocking curve's levels with at
    /// least [`MIN_BLOCKS`] blocks (conservative).
    pub standard_error: Option<f64>,
    pub window_start: f64,
    pub window_end: f64,
    pub events_in_window: usize,
    /// Rates over the first and second halves of the window (kg/s).
    pub first_half_rate: Option<f64>,
    pub second_half_rate: Option<f64>,
    /// Block length (s) at which the error estimate was taken.
    pub block_length: Option<f64>,
    /// The blocking curve, finest level first.
    #[serde(default)]
    pub blocking: Vec<BlockLevel>,
    /// Whether the blocking curve flattened (see [`plateau_reached`]); when it did not,
    /// the flux is correlated over more than an eighth of the window and the error is
    /// a lower bound.
    #[serde(default)]
    pub plateau_reached: Option<bool>,
    #[serde(default)]
    pub drift: Option<Drift>,
}

/// Fewest blocks a block-averaging level needs for its error estimate to count.
pub const MIN_BLOCKS: usize = 8;
/// Fewest discharged particles in the window for a rate.
pub const MIN_EVENTS: usize = 20;

/// The blocking curve of a correlated series sampled every `sample` seconds: the
/// standard error of its mean from repeated pairwise blocking, for every level with at
/// least [`MIN_BLOCKS`] blocks. The estimate rises with block size until blocks
/// decorrelate, then plateaus.
pub fn blocking_curve(series: &[f64], sample: f64) -> Vec<BlockLevel> {
    let mut level: Vec<f64> = series.to_vec();
    let mut block = 1;
    let mut out = Vec::new();
    while level.len() >= MIN_BLOCKS {
        let n = level.len() as f64;
        let mean = level.iter().sum::<f64>() / n;
        let var = level.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let err = (var / n).sqrt();
        out.push(BlockLevel {
            block_length: block as f64 * sample,
            blocks: level.len(),
            standard_error: err,
            uncertainty: err / (2.0 * (n - 1.0)).sqrt(),
        });
        level = level.chunks_exact(2).map(|c| 0.5 * (c[0] + c[1])).collect();
        block *= 2;
    }
    out
}

/// The level the error is taken from: the largest estimate (conservative).
fn chosen_level(curve: &[BlockLevel]) -> Option<&BlockLevel> {
    curve.iter().reduce(|best, l| {
        if l.standard_error > best.standard_error {
            l
        } else {
            best
        }
    })
}

/// Whether the blocking curve reached its plateau: its largest estimate is not at the
/// coarsest level, or the coarsest level rose over the one before by no more than the
/// coarsest level's own uncertainty. A curve of one level cannot tell.
pub fn plateau_reached(curve: &[BlockLevel]) -> Option<bool> {
    let [.., before, last] = curve else {
        return None;
    };
    let best = chosen_level(curve)?;
    Some(
        best.blocks != last.blocks
            || last.standard_error - before.standard_error <= last.uncertainty,
    )
}

/// Standard error of the mean of a correlated series by repeated pairwise blocking:
/// the largest estimate among levels with at least [`MIN_BLOCKS`] blocks.
/// Returns `(error, block size in samples)`.
pub fn block_standard_error(series: &[f64]) -> Option<(f64, usize)> {
    let curve = blocking_curve(series, 1.0);
    chosen_level(&curve).map(|l| (l.standard_error, l.block_length as usize))
}

/// The drift of `flux` (bins of `width` seconds, mean `rate`) over its window, with
/// the least-squares slope error scaled by the statistical inefficiency
/// `(block error / naive error)^2` (Flyvbjerg & Petersen 1989, eq. 19), at least 1.
fn drift(flux: &[f64], rate: f64, block_error: f64) -> Option<Drift> {
    let n = flux.len();
    if n < 3 || rate <= 0.0 {
        return None;
    }
    let nf = n as f64;
    let mid = 0.5 * (nf - 1.0);
    let sxx: f64 = (0..n).map(|k| (k as f64 - mid).powi(2)).sum();
    let sxy: f64 = flux
        .iter()
        .enumerate()
        .map(|(k, q)| (k as f64 - mid) * (q - rate))
        .sum();
    let slope = sxy / sxx;
    let residual: f64 = flux
        .iter()
        .enumerate()
        .map(|(k, q)| (q - rate - slope * (k as f64 - mid)).powi(2))
        .sum::<f64>()
        / (nf - 2.0);
    let naive_error = (residual / nf).sqrt();
    let inefficiency = if naive_error > 0.0 {
        (block_error / naive_error).powi(2).max(1.0)
    } else {
        1.0
    };
    let slope_error = (residual / sxx * inefficiency).sqrt();
    // Per bin to across the window, relative to W.
    let relative_change = slope * nf / rate;
    let standard_error = slope_error * nf / rate;
    Some(Drift {
        relative_change,
        standard_error,
        z: if standard_error > 0.0 {
            relative_change / standard_error
        } else {
            0.0
        },
    })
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
        blocking: Vec::new(),
        plateau_reached: None,
        drift: None,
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
    // The mean of the bins is the window's mass over its length.
    let rate = Some(flux.iter().sum::<f64>() / bins as f64);
    let curve = blocking_curve(&flux, width);
    let chosen = chosen_level(&curve).copied();
    let half = bins / 2;
    let first: f64 = flux[..half].iter().sum::<f64>() / half as f64;
    let second: f64 = flux[half..].iter().sum::<f64>() / (bins - half) as f64;
    estimate.rate = rate;
    estimate.standard_error = chosen.map(|l| l.standard_error);
    estimate.block_length = chosen.map(|l| l.block_length);
    estimate.plateau_reached = plateau_reached(&curve);
    estimate.drift = match (rate, chosen) {
        (Some(r), Some(l)) => drift(&flux, r, l.standard_error),
        _ => None,
    };
    estimate.blocking = curve;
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
    let drifting = estimate.drift.is_some_and(|d| d.z.abs() > DRIFT_Z_LIMIT);
    estimate.status = if rate.is_some_and(|r| r > 0.0) && !disagree && !drifting {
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

    /// W is the window's mass over its length, exactly; a Poisson flux is uncorrelated
    /// beyond one bin, so the blocking curve is flat (plateau reached) and the
    /// drift is within its error.
    #[test]
    fn rate_is_the_mean_flux_and_a_poisson_stream_is_flat() {
        let mut s = 7u64;
        let mut c = DischargeCounter::default();
        let mut t = 0.0;
        loop {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            t += -(((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64).ln() / 300.0;
            if t > 12.0 {
                break;
            }
            c.record(t, 1e-3);
        }
        let r = estimate_rate(&c, 2.0, 12.0, 0.01, false);
        let in_window = c.mass_until(12.0) - c.mass_until(2.0);
        assert!((r.rate.unwrap() - in_window / 10.0).abs() < 1e-12 * in_window);
        assert_eq!(r.plateau_reached, Some(true), "{:?}", r.blocking);
        assert!(r.blocking.len() >= 6);
        assert!(r.blocking.iter().all(|l| l.blocks >= MIN_BLOCKS));
        let d = r.drift.unwrap();
        assert!(d.z.abs() < DRIFT_Z_LIMIT, "{d:?}");
        assert_eq!(r.status, FlowStatus::Steady);
    }

    /// A flux that rises steadily by 30% across the window: the drift measures that
    /// rise and flags the window unsteady.
    #[test]
    fn a_steady_rise_is_a_drift() {
        let mut c = DischargeCounter::default();
        let (t0, t1) = (0.0, 10.0);
        // Deterministic events whose rate is q(t) = 200 (1 + 0.3 (t - 5)/10).
        let mut t = t0;
        while t < t1 {
            let q = 200.0 * (1.0 + 0.3 * (t - 5.0) / 10.0);
            t += 1.0 / q;
            c.record(t, 1.0);
        }
        let r = estimate_rate(&c, t0, t1, 0.05, false);
        let d = r.drift.unwrap();
        assert!((d.relative_change - 0.3).abs() < 0.02, "{d:?}");
        assert!(d.z > DRIFT_Z_LIMIT);
        assert_eq!(r.status, FlowStatus::Unsteady);
    }

    /// A flux that switches between two levels every quarter of the window is
    /// correlated over longer than the coarsest block (an eighth): the curve is still
    /// rising there, and the estimate says its error is not at a plateau.
    #[test]
    fn a_flux_correlated_past_the_blocks_has_no_plateau() {
        let mut c = DischargeCounter::default();
        let mut t: f64 = 0.0;
        while t < 16.0 {
            let high = (t / 4.0).floor() as i64 % 2 == 0;
            t += if high { 1.0 / 300.0 } else { 1.0 / 100.0 };
            c.record(t, 1.0);
        }
        let r = estimate_rate(&c, 0.0, 16.0, 0.01, false);
        assert_eq!(r.plateau_reached, Some(false), "{:?}", r.blocking);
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
