//! How a run that left the contact model's range is reported (both engines): the
//! overlap limit and the error that names the step, the particle and the likely cause
//! (docs/ENGINES.md, "Instability reports").

use crate::contact::material::{hertz_contact_time, hertz_max_overlap};
use crate::error::Error;

/// Overlaps beyond this fraction of the smaller minimum semi-axis mean the run has
/// left the regime the contact model (and the deepest-point solver's uniqueness
/// argument) holds in.
pub const MAX_OVERLAP_FRACTION: f64 = 0.5;

/// Approach speeds below this (m/s) count as this much when judging whether an
/// overlap can have come from an impact: a body at rest on another is not a jump.
const MIN_APPROACH: f64 = 0.05;

/// A contact whose overlap left the model's range, as an engine saw it: what
/// [`overlap_error`] needs to name the cause (both engines report through it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OverlapExcess {
    /// The lower id of a pair, or the particle touching a wall.
    pub particle: u32,
    /// The other particle, `None` for a wall.
    pub partner: Option<u32>,
    /// Normal overlap (m).
    pub overlap: f64,
    /// The smaller minimum semi-axis of the two bodies (m).
    pub scale: f64,
    /// `R*` of the contact (m).
    pub reduced_radius: f64,
    /// `m_ij` (kg), the particle's mass for a wall.
    pub reduced_mass: f64,
    /// Relative velocity along the normal (m/s), negative while approaching.
    pub approach: f64,
    /// `E*` of the pair type (Pa).
    pub effective_modulus: f64,
    pub dt: f64,
    /// Found at the priming evaluation, before any step.
    pub initial: bool,
    /// Steps completed before the failing one.
    pub step: u64,
}

/// The error for an overlap beyond [`MAX_OVERLAP_FRACTION`] of the smallest semi-axis,
/// saying why: the initial state overlapped, the time step does not resolve the contact
/// (fewer than ten steps per Hertz contact time at the impact speed; with the dt to
/// use), or the material is too soft for the impact (Hertz itself predicts an overlap
/// beyond the range; with the stiffness needed). When the bodies approach at less than a
/// tenth of the impact speed that would store the overlap, the message adds that the
/// overlap may have appeared at once (a geometry jump, to be reported).
pub fn overlap_error(x: &OverlapExcess) -> Error {
    let overlap = x.overlap;
    let scale = x.scale;
    let limit = MAX_OVERLAP_FRACTION * scale;
    // Speed of an elastic impact that would store the current Hertz energy
    // (8/15) E* sqrt(R*) delta^(5/2) on top of the remaining approach speed.
    let stored = 8.0 / 15.0 * x.effective_modulus * x.reduced_radius.sqrt() * overlap.powf(2.5);
    let speed = (x.approach.min(0.0).powi(2) + 2.0 * stored / x.reduced_mass)
        .sqrt()
        .max(1e-12);
    let contact_time =
        hertz_contact_time(x.reduced_mass, x.reduced_radius, x.effective_modulus, speed);
    let hertz_overlap =
        hertz_max_overlap(x.reduced_mass, x.reduced_radius, x.effective_modulus, speed);
    let partner = x
        .partner
        .map_or("a wall".to_string(), |j| format!("particle {j}"));
    let dt = x.dt;
    let cause = if x.initial {
        format!(
            "the initial state overlaps {partner} by {overlap:.3e} m, more than {:.0}% of the smallest \
             semi-axis ({scale:.3e} m), beyond the contact model's range: start from positions with \
             smaller overlaps (a denser insertion than the model allows)",
            MAX_OVERLAP_FRACTION * 100.0
        )
    } else if contact_time < 10.0 * dt {
        format!(
            "overlap {overlap:.3e} m with {partner} exceeds {:.0}% of the smallest semi-axis ({scale:.3e} m): \
             the time step dt = {dt:.3e} s resolves the {speed:.3} m/s contact (Hertz time {contact_time:.3e} s) \
             in only {:.1} steps; use dt <= {:.3e} s (dt \"auto\" or a smaller time.dt_fraction)",
            MAX_OVERLAP_FRACTION * 100.0,
            contact_time / dt,
            contact_time / 20.0
        )
    } else {
        // delta_max scales as E*^(-2/5): the stiffness that keeps it in range.
        let needed = x.effective_modulus * (hertz_overlap / limit).powf(2.5);
        format!(
            "overlap {overlap:.3e} m with {partner} exceeds {:.0}% of the smallest semi-axis ({scale:.3e} m): \
             a {speed:.3} m/s impact at E* = {:.3e} Pa reaches a Hertz overlap of {hertz_overlap:.3e} m, so the \
             material is too soft for this speed (the time step resolves the contact in {:.0} steps); raise \
             youngs_modulus so that E* >= {needed:.3e} Pa, or lower the impact speed",
            MAX_OVERLAP_FRACTION * 100.0,
            x.effective_modulus,
            contact_time / dt
        )
    };
    // An impact storing this overlap needs `speed`; bodies approaching far slower than
    // that may instead have met a jump in the contact geometry, which the reader should
    // be told rather than only "too soft" or "dt too large".
    let slow = (-x.approach).max(MIN_APPROACH);
    let cause = if !x.initial && speed > 10.0 * slow {
        format!(
            "{cause}. The bodies approach at only {:.3} m/s now: if no {speed:.3} m/s impact is possible \
             in this scene, the overlap appeared at once, a jump in the contact geometry; please report \
             it with the run's last checkpoint",
            (-x.approach).max(0.0)
        )
    } else {
        cause
    };
    // The step being computed (1-based), or 0 for the initial state: the same numbering
    // as the non-finite check.
    Error::Unstable {
        step: if x.initial { 0 } else { x.step + 1 },
        particle: x.particle,
        cause,
    }
}
