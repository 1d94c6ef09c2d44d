//! Host memory a CPU run will need, estimated before anything is allocated, so that a
//! scene too large for the machine is refused with the estimate and the limit instead
//! of aborting inside an allocation.

use crate::error::{Error, Result};
use crate::shape::Ellipsoid;

/// Bytes per particle besides its candidate pairs: the engine's particle arrays (body
/// 152, kind index, bounding radius and bookkeeping about 60, bounds and motions 128,
/// body matrices 144 and last-build orientation 32 for ellipsoids) and the
/// run's host copies (snapshot about 110, height band, setup), rounded up.
const PARTICLE_BYTES: f64 = 800.0;

/// Bytes per candidate pair: partner slot, history, touching flag, partner load and
/// incidence (81), plus the deepest-point warm start (32, in f32) for ellipsoids (docs/ENGINES.md,
/// "Contact records").
fn pair_bytes(shape: &Ellipsoid) -> f64 {
    if shape.is_sphere() {
        81.0
    } else {
        113.0
    }
}

/// Of the bounding-sphere candidates, the share an ellipsoid's lists keep: those not
/// left out by the orientation margin (docs/ENGINES.md, "Orientation margin"). The
/// margin leaves out little near AR 1 (`a_max - a_min` small) and most of what it can at
/// `(a_max - a_min)/a_max >= 0.5` (AR 2 or 0.5 and beyond), where the bench keeps 0.39 of
/// the candidates at AR 2 and 0.87 at AR 0.5, and a discharging AR 2 hopper 0.55; so
/// the share falls linearly from 1 to 0.6 there, an estimate on the side of more.
fn kept_share(shape: &Ellipsoid) -> f64 {
    let departure = 1.0 - shape.semi_axes.min_element() / shape.bounding_radius();
    1.0 - 0.8 * departure.min(0.5)
}

/// Estimated host bytes per particle for `shape` with neighbour skin `skin`: candidate
/// pairs are the neighbours within `2 a_max + skin`, at most about `(reach / r_v)^3` of
/// them in a dense packing (the bench measures 0.6 to 0.95 of that for spheres), half
/// of them owned.
pub fn estimated_bytes_per_particle(shape: &Ellipsoid, skin: f64) -> f64 {
    let r_v = 0.5 * shape.equivalent_diameter();
    let reach = 2.0 * shape.bounding_radius() + skin;
    let kept = kept_share(shape);
    PARTICLE_BYTES + 0.5 * (reach / r_v).powi(3) * kept * pair_bytes(shape)
}

/// Memory the system can give this process now (Linux `MemAvailable`), if known.
pub fn available_bytes() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024.0)
}

/// Refuses `particles` particles of `shape` when their estimated footprint exceeds
/// the memory available (no check where that is unknown).
pub fn check_host_memory(particles: usize, shape: &Ellipsoid, skin: f64) -> Result<()> {
    let Some(available) = available_bytes() else {
        return Ok(());
    };
    let per_particle = estimated_bytes_per_particle(shape, skin);
    let needed = particles as f64 * per_particle;
    if needed <= available {
        return Ok(());
    }
    Err(Error::config(
        "particles.count",
        particles,
        format!(
            "at most {} particles on this machine: the CPU engine needs about {:.0} bytes per \
             particle for this shape, {:.1} GB in all, and {:.1} GB of memory is available",
            (available / per_particle) as u64,
            per_particle,
            needed / 1e9,
            available / 1e9
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The estimate covers what the engine measures (`CpuEngine::memory_per_particle`
    /// in the bench at N = 1e4 to 1e6, skin 0.2 d_v: about 0.9 KB spheres, 1.3 KB
    /// AR 0.5, 1.2 KB AR 2, and a discharging AR 2 hopper's lists hold about 1.5x the
    /// bench's kept share) without overstating it by more than 2x.
    #[test]
    fn estimate_brackets_the_measured_footprint() {
        for (shape, measured) in [
            (Ellipsoid::sphere(0.0025), 950.0),
            (Ellipsoid::spheroid(0.005, 0.5), 1400.0),
            (Ellipsoid::spheroid(0.005, 2.0), 1300.0),
        ] {
            let skin = 0.2 * shape.equivalent_diameter();
            let estimate = estimated_bytes_per_particle(&shape, skin);
            assert!(
                estimate >= measured && estimate <= 2.0 * measured,
                "{shape:?}: {estimate}"
            );
        }
    }
}
